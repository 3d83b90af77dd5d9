//! aplomb-hal-dynamixel: not written yet.
