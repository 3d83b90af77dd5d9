//! Value parsers of the numeric options: every rate, duration, budget, timeout and margin is
//! checked when the command line is parsed (finite, in a documented range), before a file is
//! read or a bus is opened.

use aplomb_runtime::realtime::MAX_DURATION;

fn number(text: &str) -> Result<f64, String> {
    let x: f64 = text.trim().parse().map_err(|_| format!("`{text}` is not a number"))?;
    if x.is_finite() {
        Ok(x)
    } else {
        Err(format!("{text}: expected a finite number"))
    }
}

fn within(text: &str, lo: f64, lo_open: bool, hi: f64, unit: &str) -> Result<f64, String> {
    let x = number(text)?;
    let above = if lo_open { x > lo } else { x >= lo };
    if above && x <= hi {
        Ok(x)
    } else {
        Err(format!("{x}: expected {}{lo}, {hi}] {unit}", if lo_open { "(" } else { "[" }))
    }
}

/// A control rate, Hz: 1 to 2000.
pub fn rate(text: &str) -> Result<f64, String> {
    within(text, 1.0, false, 2000.0, "Hz")
}

/// A duration, s: more than 0, at most 30 days.
pub fn seconds(text: &str) -> Result<f64, String> {
    within(text, 0.0, true, MAX_DURATION, "s")
}

/// A duration that may be 0 (off), s: at most one hour.
pub fn seconds_or_off(text: &str) -> Result<f64, String> {
    within(text, 0.0, false, 3600.0, "s")
}

/// A budget or timeout, ms: more than 0, at most 1000.
pub fn millis(text: &str) -> Result<f64, String> {
    within(text, 0.0, true, 1000.0, "ms")
}

/// An angle margin or travel, rad: 0 to π.
pub fn small_angle(text: &str) -> Result<f64, String> {
    within(text, 0.0, false, std::f64::consts::PI, "rad")
}

/// A length or scale factor: more than 0, at most 1000.
pub fn positive(text: &str) -> Result<f64, String> {
    within(text, 0.0, true, 1000.0, "")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rates_durations_and_timeouts_refuse_what_would_stall_or_spin_the_loop() {
        for bad in ["0", "nan", "NaN", "inf", "-inf", "-1", "0.01", "1e9", "", "x"] {
            assert!(rate(bad).is_err(), "rate {bad}");
        }
        assert_eq!(rate("200"), Ok(200.0));
        for bad in ["0", "nan", "inf", "-3", "1e9"] {
            assert!(seconds(bad).is_err(), "seconds {bad}");
            assert!(millis(bad).is_err(), "millis {bad}");
        }
        assert_eq!(seconds_or_off("0"), Ok(0.0));
        assert!(seconds_or_off("-1").is_err() && seconds_or_off("nan").is_err() && seconds_or_off("inf").is_err());
        assert_eq!(millis("4"), Ok(4.0));
        assert!(millis("1001").is_err());
        assert!(rate("0").unwrap_err().contains("[1, 2000] Hz"));
    }
}
