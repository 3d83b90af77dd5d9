//! aplomb-ik: not written yet.
