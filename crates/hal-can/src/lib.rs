//! aplomb-hal-can: not written yet.
