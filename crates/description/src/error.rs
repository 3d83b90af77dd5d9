//! The one error type of every loader and of the exporter.

use std::fmt;

use aplomb_model::{CompileError, SourceSpan};

/// What kind of failure a [`DescriptionError`] reports.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum ErrorKind {
    /// The file could not be read or written.
    Io,
    /// The text is not well-formed YAML or XML.
    Syntax,
    /// Well-formed, but a value is of the wrong type, missing, out of range or inconsistent.
    Invalid,
    /// A valid construct this crate does not import (see the crate's `## Limitations`).
    Unsupported,
}

/// Why a robot description could not be loaded or exported: the file, the line and column
/// where known, the field path inside the description (`links.foo.inertial.mass`,
/// `joint[r_knee]/limit@lower`), and what was expected and what was found.
///
/// Displayed as `file:line:column: path: message`.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub struct DescriptionError {
    /// What kind of failure.
    pub kind: ErrorKind,
    /// The file, as given to the loader (or the name given to a `from_*_str` loader).
    pub file: String,
    /// 1-based line and column, when known.
    pub span: Option<SourceSpan>,
    /// The field path inside the description; empty when the error concerns the whole file.
    pub path: String,
    /// What was expected and what was found.
    pub message: String,
}

impl fmt::Display for DescriptionError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file)?;
        if let Some(span) = &self.span {
            write!(f, ":{}:{}", span.line, span.column)?;
        }
        write!(f, ": ")?;
        if !self.path.is_empty() {
            write!(f, "{}: ", self.path)?;
        }
        write!(f, "{}", self.message)
    }
}

impl DescriptionError {
    /// A new error.
    pub(crate) fn new(
        kind: ErrorKind,
        file: &str,
        span: Option<SourceSpan>,
        path: impl Into<String>,
        message: impl Into<String>,
    ) -> Self {
        Self { kind, file: file.to_owned(), span, path: path.into(), message: message.into() }
    }

    /// An [`ErrorKind::Invalid`] error.
    pub(crate) fn invalid(
        file: &str,
        span: Option<SourceSpan>,
        path: impl Into<String>,
        message: impl Into<String>,
    ) -> Self {
        Self::new(ErrorKind::Invalid, file, span, path, message)
    }

    /// An [`ErrorKind::Io`] error.
    pub(crate) fn io(file: &str, error: &std::io::Error) -> Self {
        Self::new(ErrorKind::Io, file, None, "", format!("cannot access the file: {error}"))
    }

    /// A compile error of the spec, its `bodies[i]` path translated by `rename` into the
    /// vocabulary of the source format.
    pub(crate) fn from_compile(file: &str, error: CompileError, rename: impl Fn(usize, &str) -> String) -> Self {
        let path = translate_body_path(&error.path, rename);
        Self::new(ErrorKind::Invalid, file, error.span, path, error.message)
    }
}

/// Rewrites `bodies[i].rest` with `rename(i, rest)`; other paths are returned unchanged.
fn translate_body_path(path: &str, rename: impl Fn(usize, &str) -> String) -> String {
    if let Some(tail) = path.strip_prefix("bodies[") {
        if let Some((index, rest)) = tail.split_once(']') {
            if let Ok(i) = index.parse::<usize>() {
                return rename(i, rest.strip_prefix('.').unwrap_or(rest));
            }
        }
    }
    path.to_owned()
}

/// `SourceSpan` from a 1-based line and column.
#[cfg(test)]
pub(crate) fn span(line: usize, column: usize) -> Option<SourceSpan> {
    Some(SourceSpan { line, column })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn body_paths_are_translated_and_others_kept() {
        let r = |i: usize, rest: &str| format!("links.l{i}.{rest}");
        assert_eq!(translate_body_path("bodies[3].joint.limits", r), "links.l3.joint.limits");
        assert_eq!(translate_body_path("frames[1]", r), "frames[1]");
        assert_eq!(translate_body_path("bodies", r), "bodies");
    }

    #[test]
    fn display_names_file_line_path_and_message() {
        let e = DescriptionError::invalid("a.yaml", span(4, 7), "links.foo.inertial.mass", "expected ≥ 0, found -1");
        assert_eq!(e.to_string(), "a.yaml:4:7: links.foo.inertial.mass: expected ≥ 0, found -1");
    }
}
