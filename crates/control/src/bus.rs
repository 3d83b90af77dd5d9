//! An object-safe view of any `ServoBus`, so one controller drives Dynamixel, CAN and
//! simulated buses side by side.

use aplomb_hal::{Error as _, ErrorKind, ServoBus, ServoCommand, ServoId, ServoReading};

/// What the controller needs of a bus, with errors reduced to their [`ErrorKind`] (no string
/// formatting on the hot path). Every [`ServoBus`] is one.
pub trait Bus {
    /// The servos of the bus, in slot order.
    fn servo_ids(&self) -> &[ServoId];
    /// One group read.
    fn read_states(&mut self, out: &mut [ServoReading]) -> Result<(), ErrorKind>;
    /// One group write.
    fn write_targets(&mut self, targets: &[ServoCommand]) -> Result<(), ErrorKind>;
    /// Torque on or off for the whole bus.
    fn set_torque(&mut self, enable: bool) -> Result<(), ErrorKind>;
    /// Restarts the servo in `slot`, clearing a latched hardware fault, with whatever set-up
    /// its backend applies at start applied again; torque is off afterwards. Blocks until it
    /// answers or the backend gives up. A bus that cannot reboot a servo says so
    /// ([`ErrorKind::Other`], the default), and the fault policy stops the robot safely.
    fn reboot(&mut self, slot: usize) -> Result<(), ErrorKind> {
        let _ = slot;
        Err(ErrorKind::Other)
    }
}

impl<B: ServoBus> Bus for B {
    fn servo_ids(&self) -> &[ServoId] {
        ServoBus::servo_ids(self)
    }
    fn read_states(&mut self, out: &mut [ServoReading]) -> Result<(), ErrorKind> {
        ServoBus::read_states(self, out).map_err(|e| e.kind())
    }
    fn write_targets(&mut self, targets: &[ServoCommand]) -> Result<(), ErrorKind> {
        ServoBus::write_targets(self, targets).map_err(|e| e.kind())
    }
    fn set_torque(&mut self, enable: bool) -> Result<(), ErrorKind> {
        ServoBus::set_torque(self, enable).map_err(|e| e.kind())
    }
    fn reboot(&mut self, slot: usize) -> Result<(), ErrorKind> {
        let id = *ServoBus::servo_ids(self).get(slot).ok_or(ErrorKind::Other)?;
        ServoBus::reboot(self, id).map_err(|e| e.kind())
    }
}
