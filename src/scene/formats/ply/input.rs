//! The bytes of a PLY file: in memory as read, or inflated from gzip only as far as the reader
//! asks, so that what a gzipped file holds beyond its declared elements (padding that inflates
//! to gigabytes) is never inflated into memory.

use super::*;
use flate2::bufread::MultiGzDecoder;

/// Deflate's largest ratio (a 258-byte match in about two bits, so about 1032 : 1), rounded up:
/// the most inflated bytes one compressed byte can stand for. Bounds declared counts before
/// anything is inflated for them.
pub(super) const MAX_RATIO: u64 = 1100;

/// How far ahead of the reader inflated bytes are kept, and the step they are inflated in.
const STEP: usize = 64 << 10;

pub(super) enum Src<'a> {
    Plain(&'a [u8]),
    Gz {
        decoder: Box<MultiGzDecoder<&'a [u8]>>,
        /// The compressed file's length.
        len: usize,
    },
}

pub(super) struct Input<'a> {
    src: Src<'a>,
    /// Inflated bytes from offset `base` on (gzip only).
    buf: Vec<u8>,
    base: usize,
    /// The gzip stream has ended.
    eof: bool,
}

impl<'a> Input<'a> {
    pub(super) fn new(bytes: &'a [u8], gz: bool) -> Input<'a> {
        let src = if gz {
            Src::Gz {
                decoder: Box::new(MultiGzDecoder::new(bytes)),
                len: bytes.len(),
            }
        } else {
            Src::Plain(bytes)
        };
        Input {
            src,
            buf: Vec::new(),
            base: 0,
            eof: false,
        }
    }

    /// The whole data, when it is in memory as read (not gzipped).
    pub(super) fn plain(&self) -> Option<&'a [u8]> {
        match self.src {
            Src::Plain(d) => Some(d),
            Src::Gz { .. } => None,
        }
    }

    /// The most bytes the data can hold from `pos` on: exact for a plain file; for gzip what is
    /// inflated already plus [`MAX_RATIO`] times the compressed bytes not yet read.
    pub(super) fn bound_after(&self, pos: usize) -> u64 {
        match &self.src {
            Src::Plain(d) => d.len().saturating_sub(pos) as u64,
            Src::Gz { decoder, .. } => {
                let buffered = (self.base + self.buf.len()).saturating_sub(pos) as u64;
                if self.eof {
                    buffered
                } else {
                    buffered.saturating_add(
                        (decoder.get_ref().len() as u64 + 1).saturating_mul(MAX_RATIO),
                    )
                }
            }
        }
    }

    /// Make bytes `pos..pos + n` available if the data has them; `Ok(false)` if it ends first.
    /// Bytes before `pos` may be forgotten: the reader never goes back.
    pub(super) fn ensure(&mut self, ctx: Ctx, pos: usize, n: usize) -> Result<bool, SceneError> {
        let want = pos.saturating_add(n);
        let (decoder, len) = match &mut self.src {
            Src::Plain(d) => return Ok(want <= d.len()),
            Src::Gz { decoder, len } => (decoder, len),
        };
        if pos > self.base + (1 << 20) && pos <= self.base + self.buf.len() {
            self.buf.drain(..pos - self.base);
            self.base = pos;
        }
        while self.base + self.buf.len() < want && !self.eof {
            if (self.base + self.buf.len()) as u64 >= MAX_INFLATED_BYTES {
                let consumed = (*len - decoder.get_ref().len()) as u64;
                return Err(SceneError::new(
                    FileLoc::byte(ctx.path, consumed),
                    format!(
                        "the gzip data inflates to more than {} GiB, pinhole's limit for a PLY file",
                        MAX_INFLATED_BYTES >> 30
                    ),
                ));
            }
            let old = self.buf.len();
            let step = (want - (self.base + old)).clamp(STEP, 16 << 20);
            self.buf.resize(old + step, 0);
            let got = loop {
                match decoder.read(&mut self.buf[old..]) {
                    Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                    r => break r,
                }
            };
            match got {
                Ok(0) => {
                    self.buf.truncate(old);
                    self.eof = true;
                }
                Ok(k) => self.buf.truncate(old + k),
                Err(e) => {
                    self.buf.truncate(old);
                    let consumed = (*len - decoder.get_ref().len()) as u64;
                    return Err(if e.kind() == std::io::ErrorKind::UnexpectedEof {
                        SceneError::new(
                            FileLoc::byte(ctx.path, *len as u64),
                            "the gzip data ends early (the file is truncated)",
                        )
                    } else {
                        SceneError::new(
                            FileLoc::byte(ctx.path, consumed),
                            format!("the gzip data is corrupt: {e}"),
                        )
                    });
                }
            }
        }
        Ok(self.base + self.buf.len() >= want)
    }

    /// Bytes `pos..pos + n`, after [`Input::ensure`] said they are there.
    pub(super) fn get(&self, pos: usize, n: usize) -> &[u8] {
        match self.src {
            Src::Plain(d) => &d[pos..pos + n],
            Src::Gz { .. } => &self.buf[pos - self.base..pos - self.base + n],
        }
    }

    /// The bytes from `pos` to the end of the data or `pos + max`, whichever comes first.
    pub(super) fn upto(&mut self, ctx: Ctx, pos: usize, max: usize) -> Result<&[u8], SceneError> {
        self.ensure(ctx, pos, max)?;
        let end = match self.src {
            Src::Plain(d) => d.len(),
            Src::Gz { .. } => self.base + self.buf.len(),
        };
        let n = end.min(pos + max).saturating_sub(pos);
        Ok(if n == 0 { &[] } else { self.get(pos, n) })
    }

    /// Whether the gzip stream went on past what the reader asked for.
    pub(super) fn is_gz(&self) -> bool {
        matches!(self.src, Src::Gz { .. })
    }
}
