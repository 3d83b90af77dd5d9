//! Motion correction (work in progress: the coach–trainee correction lands here).
#![deny(missing_docs)]
