//! aplomb-balance: not written yet.
