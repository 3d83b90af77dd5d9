//! A manual clock the simulator advances, shareable with a controller.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use aplomb_hal::Clock;

/// A clock that only moves when told to. Clones share one time, so a controller holding a clone
/// sees the time the simulator advanced. Cheap to read (one atomic load), `Send + Sync`.
///
/// ```
/// use aplomb_hal::Clock;
/// use aplomb_hal_sim::ManualClock;
///
/// let clock = ManualClock::default();
/// let seen_by_controller = clock.clone();
/// clock.advance(0.004);
/// assert_eq!(seen_by_controller.now(), 0.004);
/// ```
#[derive(Clone, Debug, Default)]
pub struct ManualClock {
    seconds_bits: Arc<AtomicU64>,
}

impl ManualClock {
    /// A clock reading `seconds`.
    pub fn starting_at(seconds: f64) -> Self {
        let clock = Self::default();
        clock.set(seconds);
        clock
    }

    /// Sets the time in s.
    pub fn set(&self, seconds: f64) {
        self.seconds_bits.store(seconds.to_bits(), Ordering::Release);
    }

    /// Moves the time forward by `dt` s.
    pub fn advance(&self, dt: f64) {
        self.set(self.now() + dt);
    }
}

impl Clock for ManualClock {
    fn now(&self) -> f64 {
        f64::from_bits(self.seconds_bits.load(Ordering::Acquire))
    }
}
