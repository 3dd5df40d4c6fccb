//! The binary data sections, little- and big-endian.

use super::*;

pub(super) struct Binary<'a> {
    pub(super) ctx: Ctx<'a>,
    pub(super) data: &'a [u8],
    pub(super) pos: usize,
    pub(super) big: bool,
    /// Where the last value started.
    pub(super) last: usize,
}

impl Data for Binary<'_> {
    fn start_item(&mut self, _: &Element, _: u64) -> Result<(), SceneError> {
        Ok(())
    }

    fn value(&mut self, ty: Scalar, e: &Element, i: u64, prop: &str) -> Result<f64, SceneError> {
        let n = ty.size();
        let Some(bytes) = self.data.get(self.pos..self.pos + n) else {
            return Err(self.ctx.err(
                Pos::Byte(self.pos as u64),
                format!(
                    "the file ends inside {} of the {} declared, at property `{}` (is it truncated?)",
                    item_name(e, i),
                    e.count,
                    shorten(prop)
                ),
            ));
        };
        self.last = self.pos;
        self.pos += n;
        Ok(ty.decode(bytes, self.big))
    }

    fn list_len(
        &mut self,
        len: Scalar,
        item: Scalar,
        e: &Element,
        i: u64,
        prop: &str,
    ) -> Result<u64, SceneError> {
        let n = self.value(len, e, i, prop)?;
        if n < 0.0 {
            return Err(self.ctx.err(
                Pos::Byte(self.last as u64),
                format!(
                    "{}: list `{}` has negative length {n}",
                    item_name(e, i),
                    shorten(prop)
                ),
            ));
        }
        let n = n as u64;
        let left = (self.data.len() - self.pos) as u64;
        if n.saturating_mul(item.size() as u64) > left {
            return Err(self.ctx.err(
                Pos::Byte(self.last as u64),
                format!(
                    "{}: list `{}` declares {n} items, more than the {left} bytes left in the file can hold (is it truncated?)",
                    item_name(e, i),
                    shorten(prop)
                ),
            ));
        }
        Ok(n)
    }

    fn end_item(&mut self, _: &Element, _: u64) -> Result<(), SceneError> {
        Ok(())
    }

    fn pos(&self) -> Pos {
        Pos::Byte(self.last as u64)
    }

    fn trailing(&mut self) -> Option<(Pos, String)> {
        let left = self.data.len() - self.pos;
        (left > 0).then(|| {
            (
                Pos::Byte(self.pos as u64),
                format!("{left} byte(s) after the last element are ignored"),
            )
        })
    }
}
