//! The PLY header: its format line, elements and their typed properties.

use super::*;

/// A PLY scalar type.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    pub(super) fn parse(s: &str) -> Option<Scalar> {
        Some(match s {
            "char" | "int8" => Scalar::I8,
            "uchar" | "uint8" => Scalar::U8,
            "short" | "int16" => Scalar::I16,
            "ushort" | "uint16" => Scalar::U16,
            "int" | "int32" => Scalar::I32,
            "uint" | "uint32" => Scalar::U32,
            "float" | "float32" => Scalar::F32,
            "double" | "float64" => Scalar::F64,
            _ => return None,
        })
    }

    pub(super) fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }

    pub(super) fn is_int(self) -> bool {
        !matches!(self, Scalar::F32 | Scalar::F64)
    }

    /// The range of an integer type (every PLY integer fits an f64 exactly).
    pub(super) fn range(self) -> (f64, f64) {
        match self {
            Scalar::I8 => (i8::MIN as f64, i8::MAX as f64),
            Scalar::U8 => (0.0, u8::MAX as f64),
            Scalar::I16 => (i16::MIN as f64, i16::MAX as f64),
            Scalar::U16 => (0.0, u16::MAX as f64),
            Scalar::I32 => (i32::MIN as f64, i32::MAX as f64),
            Scalar::U32 => (0.0, u32::MAX as f64),
            Scalar::F32 | Scalar::F64 => (f64::NEG_INFINITY, f64::INFINITY),
        }
    }

    pub(super) fn name(self) -> &'static str {
        match self {
            Scalar::I8 => "char",
            Scalar::U8 => "uchar",
            Scalar::I16 => "short",
            Scalar::U16 => "ushort",
            Scalar::I32 => "int",
            Scalar::U32 => "uint",
            Scalar::F32 => "float",
            Scalar::F64 => "double",
        }
    }

    /// Decode one value; `b` holds exactly `self.size()` bytes.
    pub(super) fn decode(self, b: &[u8], big: bool) -> f64 {
        fn arr<const N: usize>(b: &[u8], big: bool) -> [u8; N] {
            let mut a = [0u8; N];
            a.copy_from_slice(&b[..N]);
            if big {
                a.reverse();
            }
            a
        }
        match self {
            Scalar::I8 => b[0] as i8 as f64,
            Scalar::U8 => b[0] as f64,
            Scalar::I16 => i16::from_le_bytes(arr(b, big)) as f64,
            Scalar::U16 => u16::from_le_bytes(arr(b, big)) as f64,
            Scalar::I32 => i32::from_le_bytes(arr(b, big)) as f64,
            Scalar::U32 => u32::from_le_bytes(arr(b, big)) as f64,
            Scalar::F32 => f32::from_le_bytes(arr(b, big)) as f64,
            Scalar::F64 => f64::from_le_bytes(arr(b, big)),
        }
    }
}

pub(super) const TYPE_NAMES: &str =
    "char, uchar, short, ushort, int, uint, float, double, or int8 ... float64";

/// A property's type.
#[derive(Clone, Copy, Debug)]
pub(super) enum Ty {
    Scalar(Scalar),
    List { len: Scalar, item: Scalar },
}

#[derive(Debug)]
pub(super) struct Prop {
    pub(super) name: String,
    pub(super) ty: Ty,
}

#[derive(Debug)]
pub(super) struct Element {
    pub(super) name: String,
    pub(super) count: u64,
    pub(super) props: Vec<Prop>,
    /// The header line that declares it.
    pub(super) line: usize,
}

impl Element {
    pub(super) fn prop(&self, name: &str) -> Option<usize> {
        self.props.iter().position(|p| p.name == name)
    }

    /// The fewest bytes one item can take: binary, its scalars and list lengths; ASCII, one
    /// character and a separator per value.
    pub(super) fn min_bytes(&self, format: Format) -> u64 {
        match format {
            Format::Ascii => (2 * self.props.len() as u64).saturating_sub(1),
            Format::Binary { .. } => self
                .props
                .iter()
                .map(|p| match p.ty {
                    Ty::Scalar(s) | Ty::List { len: s, .. } => s.size() as u64,
                })
                .sum(),
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Format {
    Ascii,
    Binary { big: bool },
}

pub(super) struct Header {
    pub(super) format: Format,
    pub(super) elements: Vec<Element>,
    /// Offset of the first data byte.
    pub(super) data_start: usize,
    /// Lines in the header, `end_header` included.
    pub(super) lines: usize,
}

/// Read the header, up to and including its `end_header` line.
pub(super) fn header(ctx: Ctx, data: &[u8]) -> Result<Header, SceneError> {
    if data.is_empty() {
        return Err(ctx.err(Pos::File, "the file is empty"));
    }
    let mut pos = 0usize;
    let mut line = 0usize;
    let mut format: Option<Format> = None;
    let mut elements: Vec<Element> = Vec::new();
    loop {
        if pos >= data.len() {
            return Err(ctx.line(
                line.max(1),
                "the header ends without an `end_header` line (is the file truncated?)",
            ));
        }
        let end = data[pos..]
            .iter()
            .position(|&b| b == b'\n')
            .map_or(data.len(), |i| pos + i);
        let raw = &data[pos..end];
        pos = end + 1;
        line += 1;
        if line == 1 {
            if raw.trim_ascii() != b"ply" {
                let head = String::from_utf8_lossy(&raw[..raw.len().min(40)]).into_owned();
                return Err(ctx.line(
                    1,
                    format!(
                        "not a PLY file: it must start with a line `ply`, not `{}`",
                        shorten(&head)
                    ),
                ));
            }
            continue;
        }
        let Ok(text) = std::str::from_utf8(raw) else {
            return Err(ctx.line(line, "the header line is not ASCII text"));
        };
        let mut words = text.split_ascii_whitespace();
        let Some(keyword) = words.next() else {
            continue;
        };
        let rest: Vec<&str> = words.collect();
        match keyword {
            "comment" | "obj_info" => {}
            "format" => {
                if format.is_some() {
                    return Err(ctx.line(line, "a second `format` line"));
                }
                let f = match rest.first().copied() {
                    Some("ascii") => Format::Ascii,
                    Some("binary_little_endian") => Format::Binary { big: false },
                    Some("binary_big_endian") => Format::Binary { big: true },
                    other => {
                        return Err(ctx.line(
                            line,
                            format!(
                                "unknown PLY format `{}` (expected ascii, binary_little_endian or binary_big_endian)",
                                shorten(other.unwrap_or(""))
                            ),
                        ));
                    }
                };
                match rest.get(1).copied() {
                    Some("1.0" | "1") if rest.len() == 2 => {}
                    v => {
                        return Err(ctx.line(
                            line,
                            format!(
                                "unsupported PLY version `{}` (pinhole reads 1.0)",
                                shorten(v.unwrap_or(""))
                            ),
                        ));
                    }
                }
                format = Some(f);
            }
            "element" => {
                let [name, count] = rest[..] else {
                    return Err(ctx.line(line, "expected `element <name> <count>`"));
                };
                let count: u64 = count.parse().map_err(|_| {
                    ctx.line(
                        line,
                        format!(
                            "element `{}` count `{}` is not a non-negative integer",
                            shorten(name),
                            shorten(count)
                        ),
                    )
                })?;
                if elements.iter().any(|e| e.name == name) {
                    return Err(ctx.line(
                        line,
                        format!("element `{}` is declared twice", shorten(name)),
                    ));
                }
                elements.push(Element {
                    name: name.to_string(),
                    count,
                    props: Vec::new(),
                    line,
                });
            }
            "property" => {
                let Some(element) = elements.last_mut() else {
                    return Err(ctx.line(line, "a `property` before any `element`"));
                };
                let ty_name = |s: &str| {
                    Scalar::parse(s).ok_or_else(|| {
                        ctx.line(
                            line,
                            format!(
                                "unknown property type `{}` (PLY types are {TYPE_NAMES})",
                                shorten(s)
                            ),
                        )
                    })
                };
                let (ty, name) = match rest[..] {
                    ["list", len, item, name] => {
                        let len = ty_name(len)?;
                        if !len.is_int() {
                            return Err(ctx.line(
                                line,
                                format!("list length type `{}` is not an integer type", len.name()),
                            ));
                        }
                        (
                            Ty::List {
                                len,
                                item: ty_name(item)?,
                            },
                            name,
                        )
                    }
                    ["list", ..] => {
                        return Err(ctx.line(
                            line,
                            "expected `property list <length type> <item type> <name>`",
                        ));
                    }
                    [ty, name] => (Ty::Scalar(ty_name(ty)?), name),
                    _ => return Err(ctx.line(line, "expected `property <type> <name>`")),
                };
                if element.prop(name).is_some() {
                    return Err(ctx.line(
                        line,
                        format!(
                            "property `{}` of element `{}` is declared twice",
                            shorten(name),
                            shorten(&element.name)
                        ),
                    ));
                }
                element.props.push(Prop {
                    name: name.to_string(),
                    ty,
                });
            }
            "end_header" => {
                let Some(format) = format else {
                    return Err(ctx.line(line, "the header has no `format` line"));
                };
                return Ok(Header {
                    format,
                    elements,
                    data_start: pos.min(data.len()),
                    lines: line,
                });
            }
            other => {
                return Err(ctx.line(line, format!("unknown header keyword `{}`", shorten(other))));
            }
        }
    }
}
