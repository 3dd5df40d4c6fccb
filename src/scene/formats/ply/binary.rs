//! The binary data sections, little- and big-endian.

use super::input::Input;
use super::*;

pub(super) struct Binary<'a, 'i> {
    pub(super) ctx: Ctx<'a>,
    pub(super) input: &'i mut Input<'a>,
    pub(super) pos: usize,
    pub(super) big: bool,
    /// Where the last value started.
    pub(super) last: usize,
}

impl Data for Binary<'_, '_> {
    fn start_item(&mut self, _: &Element, _: u64) -> Result<(), SceneError> {
        Ok(())
    }

    fn value(&mut self, ty: Scalar, e: &Element, i: u64, prop: &str) -> Result<f64, SceneError> {
        let n = ty.size();
        if !self.input.ensure(self.ctx, self.pos, n)? {
            return Err(self.ctx.err(
                Pos::Byte(self.pos as u64),
                format!(
                    "the file ends inside {} of the {} declared, at property `{}` (is it truncated?)",
                    item_name(e, i),
                    e.count,
                    shorten(prop)
                ),
            ));
        }
        let v = ty.decode(self.input.get(self.pos, n), self.big);
        self.last = self.pos;
        self.pos += n;
        Ok(v)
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
        let left = self.input.bound_after(self.pos);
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

    fn trailing(&mut self) -> Result<Option<(Pos, String)>, SceneError> {
        let ahead = self.input.upto(self.ctx, self.pos, TRAILING_PEEK)?.len();
        if ahead == 0 {
            return Ok(None);
        }
        let msg = if ahead < TRAILING_PEEK || !self.input.is_gz() {
            let left = self.input.bound_after(self.pos);
            format!("{left} byte(s) after the last element are ignored")
        } else {
            format!(
                "the data goes on after the last element (more than {ahead} bytes): ignored, and not inflated further"
            )
        };
        Ok(Some((Pos::Byte(self.pos as u64), msg)))
    }
}
