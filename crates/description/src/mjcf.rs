//! MJCF import.

use std::path::Path;

use crate::error::{DescriptionError, ErrorKind};
use crate::robot::Robot;

pub(crate) fn load_file(path: &Path) -> Result<Robot, DescriptionError> {
    load_str("", &path.display().to_string(), path)
}

pub(crate) fn load_str(_text: &str, file: &str, _base: &Path) -> Result<Robot, DescriptionError> {
    Err(DescriptionError::new(ErrorKind::Unsupported, file, None, "", "MJCF import is not available yet"))
}
