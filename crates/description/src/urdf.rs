//! URDF import.

use crate::error::{DescriptionError, ErrorKind};
use crate::robot::Robot;

pub(crate) fn load(_text: &str, file: &str) -> Result<Robot, DescriptionError> {
    Err(DescriptionError::new(ErrorKind::Unsupported, file, None, "", "URDF import is not available yet"))
}
