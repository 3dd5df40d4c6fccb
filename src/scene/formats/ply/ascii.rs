//! The ASCII data section, read one item per line.

use super::input::Input;
use super::*;

/// The longest ASCII line (or run of blank lines before one) the reader takes, 1 MiB: an item
/// line of a few dozen numbers is far shorter, and data without a newline (zeros, binary
/// garbage) is refused after this much rather than gathered whole.
pub(super) const MAX_LINE: usize = 1 << 20;

pub(super) struct Ascii<'a, 'i> {
    pub(super) ctx: Ctx<'a>,
    pub(super) input: &'i mut Input<'a>,
    /// Absolute offset of the next unread byte.
    pub(super) pos: usize,
    /// The line `pos` is on.
    pub(super) next_line: usize,
    /// The line of the current item.
    pub(super) line: usize,
    /// The current item's line, and where in it the next word starts.
    pub(super) text: String,
    pub(super) word: usize,
}

impl Ascii<'_, '_> {
    /// Move to the next line that holds anything, into `text`; its number, or `None` at the end.
    fn next_nonblank(&mut self) -> Result<Option<usize>, SceneError> {
        let mut skipped = 0usize;
        loop {
            let chunk = self.input.upto(self.ctx, self.pos, MAX_LINE + 1)?;
            if chunk.is_empty() {
                return Ok(None);
            }
            let (raw, used) = match chunk.iter().position(|&b| b == b'\n') {
                Some(i) => (&chunk[..i], i + 1),
                None if chunk.len() <= MAX_LINE => (chunk, chunk.len()),
                None => {
                    return Err(self.ctx.line(
                        self.next_line,
                        format!(
                            "the line is longer than {} MiB: not an ASCII PLY item (is the data binary, or padded?)",
                            MAX_LINE >> 20
                        ),
                    ));
                }
            };
            let line = self.next_line;
            if raw.trim_ascii().is_empty() {
                skipped += used;
                self.pos += used;
                self.next_line += 1;
                if skipped > MAX_LINE {
                    return Err(self.ctx.line(
                        line,
                        format!(
                            "more than {} MiB of blank lines: not PLY data (is it padded?)",
                            MAX_LINE >> 20
                        ),
                    ));
                }
                continue;
            }
            let text = std::str::from_utf8(raw)
                .map_err(|_| self.ctx.line(line, "the line is not ASCII text"))?;
            self.text.clear();
            self.text.push_str(text);
            self.word = 0;
            self.pos += used;
            self.next_line += 1;
            return Ok(Some(line));
        }
    }

    /// The next word of the current line, as a range of `text`.
    fn next_word(&mut self) -> Option<(usize, usize)> {
        let b = self.text.as_bytes();
        let mut s = self.word;
        while s < b.len() && b[s].is_ascii_whitespace() {
            s += 1;
        }
        if s >= b.len() {
            self.word = s;
            return None;
        }
        let mut e = s;
        while e < b.len() && !b[e].is_ascii_whitespace() {
            e += 1;
        }
        self.word = e;
        Some((s, e))
    }
}

impl Data for Ascii<'_, '_> {
    fn start_item(&mut self, e: &Element, i: u64) -> Result<(), SceneError> {
        let Some(line) = self.next_nonblank()? else {
            return Err(self.ctx.line(
                self.next_line.saturating_sub(1).max(1),
                format!(
                    "the file ends after {i} of the {} `{}` items the header declares (is it truncated?)",
                    e.count,
                    shorten(&e.name)
                ),
            ));
        };
        self.line = line;
        Ok(())
    }

    fn value(&mut self, ty: Scalar, e: &Element, i: u64, prop: &str) -> Result<f64, SceneError> {
        let Some((s, end)) = self.next_word() else {
            return Err(self.ctx.line(
                self.line,
                format!(
                    "{}: the line ends before property `{}`",
                    item_name(e, i),
                    shorten(prop)
                ),
            ));
        };
        let w = &self.text[s..end];
        let bad = |what: &str| {
            self.ctx.line(
                self.line,
                format!(
                    "{}: property `{}` is `{}`, not {what}",
                    item_name(e, i),
                    shorten(prop),
                    shorten(w)
                ),
            )
        };
        if ty.is_int() {
            let v: i64 = w.parse().map_err(|_| bad("an integer"))?;
            let (lo, hi) = ty.range();
            if (v as f64) < lo || (v as f64) > hi {
                return Err(bad(&format!("inside the range of its type {}", ty.name())));
            }
            Ok(v as f64)
        } else {
            let v: f64 = w.parse().map_err(|_| bad("a number"))?;
            // A float property holds what an f32 can; the binary twin of the file reads the same.
            Ok(if ty == Scalar::F32 {
                v as f32 as f64
            } else {
                v
            })
        }
    }

    fn list_len(
        &mut self,
        len: Scalar,
        _item: Scalar,
        e: &Element,
        i: u64,
        prop: &str,
    ) -> Result<u64, SceneError> {
        let n = self.value(len, e, i, prop)?;
        if n < 0.0 {
            return Err(self.ctx.line(
                self.line,
                format!(
                    "{}: list `{}` has negative length {n}",
                    item_name(e, i),
                    shorten(prop)
                ),
            ));
        }
        // The items are read from this line's words, which end the loop if the length lies.
        Ok(n as u64)
    }

    fn end_item(&mut self, e: &Element, i: u64) -> Result<(), SceneError> {
        match self.next_word() {
            None => Ok(()),
            Some((s, end)) => Err(self.ctx.line(
                self.line,
                format!(
                    "{}: unexpected `{}` after its last property (an ASCII PLY item is one line)",
                    item_name(e, i),
                    shorten(&self.text[s..end])
                ),
            )),
        }
    }

    fn pos(&self) -> Pos {
        Pos::Line(self.line)
    }

    fn trailing(&mut self) -> Result<Option<(Pos, String)>, SceneError> {
        // Look a little way ahead only: padding after the data is not inflated or read whole.
        let ahead = self.input.upto(self.ctx, self.pos, TRAILING_PEEK)?;
        let Some(at) = ahead.iter().position(|b| !b.is_ascii_whitespace()) else {
            return Ok(None);
        };
        let line = self.next_line + ahead[..at].iter().filter(|&&b| b == b'\n').count();
        Ok(Some((
            Pos::Line(line),
            "text after the last element is ignored".into(),
        )))
    }
}
