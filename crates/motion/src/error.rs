//! Errors of the motion crate: where (source and line, or the field) and what.

/// Why a motion, a mapping or a constraint set cannot be used.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum MotionError {
    /// A text input (CSV, BVH) is malformed.
    #[error("{file}:{line}: {message}")]
    Parse {
        /// The file or stream name given by the caller.
        file: String,
        /// 1-based line.
        line: usize,
        /// What is wrong and what was expected.
        message: String,
    },
    /// A name (joint, body, channel, constraint) does not exist where it is looked up.
    #[error("{what} `{name}` not found in {place}")]
    Unknown {
        /// Kind of name.
        what: &'static str,
        /// The name.
        name: String,
        /// Where it was looked up.
        place: String,
    },
    /// A value is out of range.
    #[error("{field}: expected {expected}, found {found}")]
    Invalid {
        /// Field path.
        field: String,
        /// What is allowed.
        expected: &'static str,
        /// The value given.
        found: String,
    },
}
