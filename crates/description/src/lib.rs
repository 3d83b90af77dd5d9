//! aplomb-description: not written yet.
