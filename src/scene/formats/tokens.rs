//! A whitespace tokenizer that remembers line numbers, shared by the `.ray` and NFF readers.
//!
//! Both formats are read the way their reference parsers read them, as a stream of
//! whitespace-separated words (the `.ray` parser used `fscanf`, the SPD generators print a cone on
//! one line where NFF.TXT shows two), so the layout of the file does not matter but every number
//! still reports the line it sits on.

use crate::error::{FileLoc, SceneError};
use std::path::{Path, PathBuf};

/// One word of the input and the 1-based line it starts on.
#[derive(Clone, Copy, Debug)]
pub struct Token<'a> {
    /// The word itself.
    pub text: &'a str,
    /// The line it starts on.
    pub line: usize,
}

/// A cursor over the words of a text file.
pub struct Tokens<'a> {
    path: PathBuf,
    text: &'a str,
    pos: usize,
    line: usize,
    /// The line of the last word taken.
    last_line: usize,
    /// What starts a comment running to the end of the line, if the format has comments.
    comment: Option<&'static str>,
}

impl<'a> Tokens<'a> {
    /// Tokenize `text`, which was read from `path`. `comment` starts a comment to the end of the line.
    pub fn new(path: &Path, text: &'a str, comment: Option<&'static str>) -> Self {
        Tokens {
            path: path.to_path_buf(),
            text,
            pos: 0,
            line: 1,
            last_line: 1,
            comment,
        }
    }

    /// The file being read.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The location of a line of this file.
    pub fn loc(&self, line: usize) -> FileLoc {
        FileLoc::line(&self.path, line)
    }

    /// An error at `line`.
    pub fn error(&self, line: usize, message: impl Into<String>) -> SceneError {
        SceneError::new(self.loc(line), message)
    }

    /// The line the cursor is on (where the next token starts, or the last line at the end).
    pub fn line(&mut self) -> usize {
        self.skip_space();
        self.line
    }

    fn skip_space(&mut self) {
        let bytes = self.text.as_bytes();
        while self.pos < bytes.len() {
            let c = bytes[self.pos];
            if c == b'\n' {
                self.line += 1;
                self.pos += 1;
            } else if c.is_ascii_whitespace() {
                self.pos += 1;
            } else if self
                .comment
                .is_some_and(|cc| bytes[self.pos..].starts_with(cc.as_bytes()))
            {
                while self.pos < bytes.len() && bytes[self.pos] != b'\n' {
                    self.pos += 1;
                }
            } else {
                break;
            }
        }
    }

    /// The next word without consuming it.
    pub fn peek(&mut self) -> Option<Token<'a>> {
        self.skip_space();
        if self.pos >= self.text.len() {
            return None;
        }
        let rest = &self.text[self.pos..];
        let mut end = rest
            .find(|c: char| c.is_ascii_whitespace())
            .unwrap_or(rest.len());
        if let Some(c) = self.comment
            && let Some(at) = rest[..end].find(c)
        {
            // A comment may start inside a word (`1.0#x`): the word ends there.
            end = at.max(1);
        }
        Some(Token {
            text: &rest[..end],
            line: self.line,
        })
    }

    /// The next word.
    #[allow(clippy::should_implement_trait)] // it returns a borrowed token with its line, not an Iterator item
    pub fn next(&mut self) -> Option<Token<'a>> {
        let t = self.peek()?;
        self.pos += t.text.len();
        self.last_line = t.line;
        Some(t)
    }

    /// The next word, or an error that says what was expected.
    ///
    /// At the end of the file the error names the last line with a word on it, where the
    /// truncated item is, not the empty line after the final newline.
    pub fn expect(&mut self, what: &str) -> Result<Token<'a>, SceneError> {
        match self.next() {
            Some(t) => Ok(t),
            None => Err(self.error(
                self.last_line,
                format!("unexpected end of file: expected {what}"),
            )),
        }
    }

    /// The next word as a finite number.
    pub fn f64(&mut self, what: &str) -> Result<f64, SceneError> {
        let t = self.expect(what)?;
        parse_f64(t.text)
            .ok_or_else(|| {
                self.error(
                    t.line,
                    format!("expected {what} (a number), found `{}`", shorten(t.text)),
                )
            })
            .and_then(|v| {
                if v.is_finite() {
                    Ok(v)
                } else {
                    Err(self.error(
                        t.line,
                        format!("{what} is not finite: `{}`", shorten(t.text)),
                    ))
                }
            })
    }

    /// Three finite numbers.
    pub fn vec3(&mut self, what: &str) -> Result<glam::DVec3, SceneError> {
        Ok(glam::DVec3::new(
            self.f64(what)?,
            self.f64(what)?,
            self.f64(what)?,
        ))
    }

    /// The next word as an integer (a C `%d`: optional sign, digits).
    pub fn int(&mut self, what: &str) -> Result<i64, SceneError> {
        let t = self.expect(what)?;
        t.text.parse::<i64>().map_err(|_| {
            self.error(
                t.line,
                format!("expected {what} (an integer), found `{}`", shorten(t.text)),
            )
        })
    }

    /// The next word as a count, no larger than `max`.
    ///
    /// Declared counts bound what the reader will allocate, so a file cannot ask for more memory
    /// than its own size justifies.
    pub fn count(&mut self, what: &str, max: usize) -> Result<(usize, usize), SceneError> {
        let line = self.line();
        let v = self.int(what)?;
        if v < 0 {
            return Err(self.error(line, format!("{what} is negative ({v})")));
        }
        if v as u64 > max as u64 {
            return Err(self.error(
                line,
                format!("{what} is {v}, more than this file can hold (at most {max})"),
            ));
        }
        Ok((v as usize, line))
    }

    /// How many bytes of input are left; bounds declared counts.
    pub fn remaining_bytes(&self) -> usize {
        self.text.len() - self.pos
    }
}

/// Parse a C-style float: what `strtod` and `fscanf("%f")` accept, including `.5`, `5.` and `1e5`.
pub fn parse_f64(s: &str) -> Option<f64> {
    // Rust's parser rejects neither `.5` nor `5.`; it does accept `inf`/`nan`, which callers reject.
    s.parse::<f64>().ok()
}

/// A token cut to a length fit for an error message (binary garbage can be one huge "word"):
/// at most 40 characters of printable text, control and other unprintable characters escaped
/// (`\n`, `\u{202e}`) and counted as written, `...` marking a cut.
pub fn shorten(s: &str) -> String {
    const MAX: usize = 40;
    let mut out = String::new();
    for c in s.chars() {
        let e = c.escape_debug().to_string();
        if out.chars().count() + e.chars().count() > MAX {
            out.push_str("...");
            return out;
        }
        out.push_str(&e);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_carry_their_lines() {
        let text = "a 1\n\n  b\t2.5 # comment 3\r\nc";
        let mut t = Tokens::new(Path::new("x"), text, Some("#"));
        let words: Vec<(String, usize)> = std::iter::from_fn(|| t.next())
            .map(|t| (t.text.to_string(), t.line))
            .collect();
        assert_eq!(
            words,
            vec![
                ("a".into(), 1),
                ("1".into(), 1),
                ("b".into(), 3),
                ("2.5".into(), 3),
                ("c".into(), 4)
            ]
        );
    }

    #[test]
    fn numbers_reject_words_and_infinities() {
        let mut t = Tokens::new(Path::new("f.nff"), "1e3 .5 nan x", None);
        assert_eq!(t.f64("a").unwrap(), 1000.0);
        assert_eq!(t.f64("b").unwrap(), 0.5);
        let e = t.f64("radius").unwrap_err().to_string();
        assert!(e.contains("f.nff:1") && e.contains("not finite"), "{e}");
        let e = t.f64("radius").unwrap_err().to_string();
        assert!(e.contains("expected radius"), "{e}");
        let e = t.f64("radius").unwrap_err().to_string();
        assert!(e.contains("end of file"), "{e}");
    }

    #[test]
    fn excerpts_are_short_and_printable() {
        assert_eq!(shorten("abc"), "abc");
        let long = shorten(&"x".repeat(1000));
        assert_eq!(long, format!("{}...", "x".repeat(40)));
        let nasty = shorten(&"\u{202e}\u{1b}[2J\n".repeat(50));
        assert!(nasty.chars().count() <= 43, "{nasty}");
        assert!(
            nasty.chars().all(|c| !c.is_control() && c != '\u{202e}'),
            "{nasty}"
        );
    }

    #[test]
    fn counts_are_bounded() {
        let mut t = Tokens::new(Path::new("f"), "99999999999 -1 3", None);
        assert!(
            t.count("n", 100)
                .unwrap_err()
                .to_string()
                .contains("at most 100")
        );
        assert!(
            t.count("n", 100)
                .unwrap_err()
                .to_string()
                .contains("negative")
        );
        assert_eq!(t.count("n", 100).unwrap().0, 3);
    }
}
