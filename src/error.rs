//! Errors and warnings that name where in which file they come from.
//!
//! Every scene error carries a [`FileLoc`] (after pbrt-v4's `FileLoc`): the file, and a line for
//! text formats or a byte offset for binary ones. The command line prints them as
//! `path:line: message`, the form editors and terminals turn into links.

use std::fmt;
use std::path::{Path, PathBuf};

/// Where in a file something was found.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FileLoc {
    /// The file, as the user named it (or as an include resolved it).
    pub path: PathBuf,
    /// Line or byte offset inside the file, where known.
    pub pos: Pos,
}

/// A position inside a file.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Pos {
    /// The file as a whole (it cannot be opened, it is empty, ...).
    File,
    /// A 1-based line of a text file.
    Line(usize),
    /// A 0-based byte offset into a binary file.
    Byte(u64),
}

impl FileLoc {
    /// A location naming the whole file.
    pub fn file(path: impl Into<PathBuf>) -> Self {
        FileLoc {
            path: path.into(),
            pos: Pos::File,
        }
    }

    /// A location naming a 1-based line.
    pub fn line(path: impl Into<PathBuf>, line: usize) -> Self {
        FileLoc {
            path: path.into(),
            pos: Pos::Line(line),
        }
    }

    /// A location naming a byte offset.
    pub fn byte(path: impl Into<PathBuf>, offset: u64) -> Self {
        FileLoc {
            path: path.into(),
            pos: Pos::Byte(offset),
        }
    }
}

impl fmt::Display for FileLoc {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.pos {
            Pos::File => write!(f, "{}", self.path.display()),
            Pos::Line(l) => write!(f, "{}:{}", self.path.display(), l),
            Pos::Byte(b) => write!(f, "{}: byte {}", self.path.display(), b),
        }
    }
}

/// A scene file that cannot be turned into a scene.
#[derive(Debug, thiserror::Error)]
#[error("{loc}: {message}")]
pub struct SceneError {
    /// Where the problem is.
    pub loc: FileLoc,
    /// What the problem is, in words for the user.
    pub message: String,
}

impl SceneError {
    /// An error at `loc`.
    pub fn new(loc: FileLoc, message: impl Into<String>) -> Self {
        SceneError {
            loc,
            message: message.into(),
        }
    }

    /// An error about the file as a whole.
    pub fn file(path: &Path, message: impl Into<String>) -> Self {
        Self::new(FileLoc::file(path), message)
    }

    /// The file could not be read.
    pub fn io(path: &Path, err: &std::io::Error) -> Self {
        Self::file(path, format!("cannot read: {err}"))
    }
}

/// Something in a scene that pinhole reads but does not (yet) model, or repairs.
///
/// Nothing is skipped silently: every ignored directive or feature becomes one of these.
#[derive(Clone, Debug, PartialEq)]
pub struct Warning {
    /// Where it was found.
    pub loc: FileLoc,
    /// What was ignored or changed.
    pub message: String,
}

impl fmt::Display for Warning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.loc, self.message)
    }
}

/// The library's error type.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A scene failed to load.
    #[error(transparent)]
    Scene(#[from] SceneError),
    /// The GPU side failed: no adapter, a validation error, lost device, out of memory.
    #[error(transparent)]
    Gpu(#[from] crate::gpu::GpuError),
    /// Writing an output file failed.
    #[error("{path}: {message}")]
    Output {
        /// The file being written.
        path: PathBuf,
        /// Why it failed.
        message: String,
    },
}
