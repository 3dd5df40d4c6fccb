//! The ASCII data section, read one item per line.

use super::*;

pub(super) struct Ascii<'a> {
    pub(super) ctx: Ctx<'a>,
    pub(super) data: &'a [u8],
    pub(super) pos: usize,
    /// The line `pos` is on.
    pub(super) next_line: usize,
    /// The line of the current item.
    pub(super) line: usize,
    pub(super) words: std::str::SplitAsciiWhitespace<'a>,
}

impl<'a> Ascii<'a> {
    /// The next line that holds anything, with its number.
    pub(super) fn next_nonblank(&mut self) -> Option<(&'a [u8], usize)> {
        while self.pos < self.data.len() {
            let end = self.data[self.pos..]
                .iter()
                .position(|&b| b == b'\n')
                .map_or(self.data.len(), |i| self.pos + i);
            let raw = &self.data[self.pos..end];
            let line = self.next_line;
            self.pos = end + 1;
            self.next_line += 1;
            if !raw.trim_ascii().is_empty() {
                return Some((raw, line));
            }
        }
        None
    }
}

impl Data for Ascii<'_> {
    fn start_item(&mut self, e: &Element, i: u64) -> Result<(), SceneError> {
        let Some((raw, line)) = self.next_nonblank() else {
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
        let text = std::str::from_utf8(raw)
            .map_err(|_| self.ctx.line(line, "the line is not ASCII text"))?;
        self.words = text.split_ascii_whitespace();
        Ok(())
    }

    fn value(&mut self, ty: Scalar, e: &Element, i: u64, prop: &str) -> Result<f64, SceneError> {
        let Some(w) = self.words.next() else {
            return Err(self.ctx.line(
                self.line,
                format!(
                    "{}: the line ends before property `{}`",
                    item_name(e, i),
                    shorten(prop)
                ),
            ));
        };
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
        match self.words.next() {
            None => Ok(()),
            Some(w) => Err(self.ctx.line(
                self.line,
                format!(
                    "{}: unexpected `{}` after its last property (an ASCII PLY item is one line)",
                    item_name(e, i),
                    shorten(w)
                ),
            )),
        }
    }

    fn pos(&self) -> Pos {
        Pos::Line(self.line)
    }

    fn trailing(&mut self) -> Option<(Pos, String)> {
        let (_, line) = self.next_nonblank()?;
        Some((
            Pos::Line(line),
            "text after the last element is ignored".into(),
        ))
    }
}
