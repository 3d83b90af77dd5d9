//! Finding the MIT-mode motors on a bus without knowing them: what `aplomb scan --can` runs.
//!
//! MIT-mode motors report no model number, so each id is asked in the two ways the protocols
//! offer:
//!
//! 1. Damiao's "refresh" on 0x7FF (`[id_lo, id_hi, 0xCC, 0…]`): no motion, no state change. A
//!    Damiao answers with an 8-byte reply on its Master ID whose low nibble is the id; its
//!    registers then tell its control mode, Master ID and PMAX / VMAX / TMAX, and those name the
//!    candidate models (LeRobot `damiao/tables.py` `MOTOR_LIMIT_PARAMS`).
//! 2. Otherwise the "exit motor mode" frame (`FF…FD`): the one MIT frame CubeMars AK and bgkatz
//!    drivers answer that leaves them safe — **torque off**. A reply with data byte 0 = id is a
//!    motor; its length tells the family (CubeMars 6 or 8 bytes with temperature and error
//!    code, bgkatz 7, forks 8).
//!
//! Probing switches torque off on every non-Damiao id that answers: scan a robot that is
//! resting, never one that is holding itself up.

use std::ops::RangeInclusive;
use std::time::{Duration, Instant};

use aplomb_hal::FaultFlags;

use crate::frame::CanFrame;
use crate::mit::{self, damiao, MitReply};
use crate::motor::{MotorModel, ReplyFormat};
use crate::transport::{CanTransport, TransportError};

/// What answered on one id.
#[derive(Clone, Debug, PartialEq)]
pub struct FoundMotor {
    /// The command id asked.
    pub id: u16,
    /// The CAN id the answer came on (Damiao's Master ID, 0 for CubeMars / bgkatz by default).
    pub reply_id: u16,
    /// What the answer says about the motor.
    pub kind: FoundKind,
    /// The faults the answer reports (Damiao state, CubeMars error code).
    pub fault: FaultFlags,
    /// The reported temperature in °C, where the format has one.
    pub temperature: Option<f64>,
}

/// The family an answer belongs to.
#[derive(Clone, Debug, PartialEq)]
pub enum FoundKind {
    /// A Damiao motor, with what its registers say (`None`: the register did not answer).
    Damiao {
        /// Enabled (state 1) when asked.
        enabled: bool,
        /// CTRL_MODE (1 = MIT).
        ctrl_mode: Option<u32>,
        /// PMAX, VMAX, TMAX.
        limits: Option<[f64; 3]>,
        /// The models whose default ranges these limits are.
        models: Vec<MotorModel>,
    },
    /// A reply of `len` bytes to "exit motor mode": CubeMars AK (6 or 8 bytes), bgkatz (7),
    /// a mini-cheetah fork (8: cannot be told from a CubeMars).
    Mit {
        /// Data bytes of the reply.
        len: usize,
    },
}

impl FoundMotor {
    /// The family in words, for a listing.
    pub fn describe(&self) -> String {
        match &self.kind {
            FoundKind::Damiao { enabled, ctrl_mode, limits, models } => {
                let mode = ctrl_mode
                    .map_or("CTRL_MODE ?".to_string(), |m| format!("CTRL_MODE {m} ({})", damiao::mode_name(m)));
                let limits = limits.map_or("limits ?".to_string(), |[p, v, t]| format!("PMAX {p} VMAX {v} TMAX {t}"));
                let names: Vec<_> = models.iter().map(|m| m.name()).collect();
                let models =
                    if names.is_empty() { "no model with these limits".to_string() } else { names.join(" or ") };
                let state = if *enabled { "enabled" } else { "disabled" };
                format!("Damiao, {state}, {mode}, {limits}: {models}")
            }
            FoundKind::Mit { len: 6 } => "CubeMars AK or bgkatz driver (6-byte reply)".into(),
            FoundKind::Mit { len: 7 } => "bgkatz / mini-cheetah driver (7-byte reply)".into(),
            FoundKind::Mit { len } => format!("CubeMars AK or a mini-cheetah fork ({len}-byte reply)"),
        }
    }
}

/// The first frame within `timeout` that `accept` takes; others are skipped.
fn wait_for<T: CanTransport>(
    transport: &mut T,
    timeout: Duration,
    mut accept: impl FnMut(&CanFrame) -> bool,
) -> Result<Option<CanFrame>, TransportError> {
    let deadline = Instant::now() + timeout;
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        match transport.receive(left)? {
            Some(frame) if accept(&frame) => return Ok(Some(frame)),
            Some(_) => {}
            None => return Ok(None),
        }
    }
}

fn drain<T: CanTransport>(transport: &mut T) -> Result<(), TransportError> {
    while transport.receive(Duration::ZERO)?.is_some() {}
    Ok(())
}

/// One Damiao register of motor `id`, answered on `reply_id`.
fn register<T: CanTransport>(
    transport: &mut T,
    id: u16,
    reply_id: u16,
    rid: u8,
    timeout: Duration,
) -> Result<Option<[u8; 4]>, TransportError> {
    drain(transport)?;
    let data = mit::damiao_register_request(id, mit::DAMIAO_READ, rid, [0; 4]);
    transport.send(&CanFrame::standard(mit::DAMIAO_PARAMETER_ID, &data).expect("0x7FF is a standard id"))?;
    let answer = wait_for(transport, timeout, |f| {
        f.id() == reply_id as u32
            && mit::parse_damiao_register_reply(f.data())
                .is_some_and(|(who, c, r, _)| who == id && c == mit::DAMIAO_READ && r == rid)
    })?;
    Ok(answer.and_then(|f| mit::parse_damiao_register_reply(f.data())).map(|(_, _, _, value)| value))
}

/// Asks every id of `ids` (1–0x7FF) as the module docs say, each answer awaited `timeout`.
pub fn scan<T: CanTransport>(
    transport: &mut T,
    ids: RangeInclusive<u16>,
    timeout: Duration,
) -> Result<Vec<FoundMotor>, TransportError> {
    let mut found = Vec::new();
    for id in ids.filter(|id| (1..=CanFrame::MAX_STANDARD_ID as u16).contains(id) && *id != mit::DAMIAO_PARAMETER_ID) {
        drain(transport)?;
        let [lo, hi] = id.to_le_bytes();
        let refresh = [lo, hi, mit::DAMIAO_REFRESH, 0, 0, 0, 0, 0];
        transport.send(&CanFrame::standard(mit::DAMIAO_PARAMETER_ID, &refresh).expect("0x7FF is a standard id"))?;
        let damiao_reply = wait_for(transport, timeout, |f| {
            f.len() == 8 && !f.is_extended() && f.data()[0] & 0x0F == (id as u8) & 0x0F && f.id() != id as u32
        })?;
        if let Some(frame) = damiao_reply {
            found.push(damiao_motor(transport, id, &frame, timeout)?);
            continue;
        }
        drain(transport)?;
        transport.send(&CanFrame::standard(id, &mit::DISABLE).expect("ids are standard"))?;
        let reply = wait_for(transport, timeout, |f| {
            (6..=8).contains(&f.len()) && !f.is_extended() && f.data()[0] == id as u8 && f.id() != id as u32
        })?;
        if let Some(frame) = reply {
            let ranges = MotorModel::Ak80_9.ranges(); // the fields read here do not depend on ranges
            let decoded = mit::decode_reply(ReplyFormat::CubeMars, &ranges, frame.data()).ok();
            found.push(FoundMotor {
                id,
                reply_id: frame.id() as u16,
                kind: FoundKind::Mit { len: frame.len() },
                fault: decoded.map_or(FaultFlags::NONE, |r| r.fault()),
                temperature: decoded.and_then(|r| r.temperature),
            });
        }
    }
    Ok(found)
}

fn damiao_motor<T: CanTransport>(
    transport: &mut T,
    id: u16,
    frame: &CanFrame,
    timeout: Duration,
) -> Result<FoundMotor, TransportError> {
    let reply_id = frame.id() as u16;
    let reply: MitReply = mit::decode_reply(ReplyFormat::Damiao, &MotorModel::DmJ4310.ranges(), frame.data())
        .expect("an 8-byte reply decodes");
    let ctrl_mode = register(transport, id, reply_id, damiao::CTRL_MODE, timeout)?.map(u32::from_le_bytes);
    let mut limits = [0.0; 3];
    let mut complete = true;
    for (slot, rid) in limits.iter_mut().zip([damiao::PMAX, damiao::VMAX, damiao::TMAX]) {
        match register(transport, id, reply_id, rid, timeout)? {
            Some(value) => *slot = f32::from_le_bytes(value) as f64,
            None => complete = false,
        }
    }
    let limits = complete.then_some(limits);
    let models = limits.map_or_else(Vec::new, |[p, v, t]| {
        let near = |a: f64, b: f64| (a - b).abs() <= 1e-3 * b.abs().max(1.0);
        MotorModel::ALL
            .into_iter()
            .filter(|m| m.reply_format() == ReplyFormat::Damiao)
            .filter(|m| {
                let r = m.ranges();
                near(p, r.position.max) && near(v, r.velocity.max) && near(t, r.torque.max)
            })
            .collect()
    });
    Ok(FoundMotor {
        id,
        reply_id,
        kind: FoundKind::Damiao { enabled: reply.enabled() == Some(true), ctrl_mode, limits, models },
        fault: reply.fault(),
        temperature: reply.hottest(),
    })
}
