//! aplomb-hal-sim: not written yet.
