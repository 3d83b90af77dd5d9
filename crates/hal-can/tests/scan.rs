//! `scan` against the emulator: motors it was not told about, found by what they answer.

use std::time::Duration;

use aplomb_hal::FaultFlags;
use aplomb_hal_can::config::{InterfaceConfig, MotorConfig};
use aplomb_hal_can::emulator::{AdapterFirmware, Emulator, EmulatorConfig, Fault};
use aplomb_hal_can::motor::MotorModel;
use aplomb_hal_can::scan::{scan, FoundKind};
use aplomb_hal_can::transport::AnyTransport;

#[test]
fn scan_finds_each_family_with_its_state_and_leaves_the_others_alone() {
    let motors: Vec<MotorConfig> = [
        (1, MotorModel::DmJ4310_48v),
        (2, MotorModel::Dm4340),
        (3, MotorModel::Ak80_9),
        (4, MotorModel::Ak60_6),
        (5, MotorModel::MiniCheetah),
    ]
    .into_iter()
    .map(|(id, model)| MotorConfig::new(id, model, 0.0, 0.0))
    .collect();
    for adapter in [AdapterFirmware::Lawicel, AdapterFirmware::CanableStock] {
        let mut config = EmulatorConfig::for_motors(&motors);
        config.adapter = adapter;
        config.s7_bitrate = if adapter == AdapterFirmware::CanableStock { 750_000 } else { 800_000 };
        config.motors[1].ctrl_mode = 2;
        config.motors[3].short_reply = true;
        let emulator = Emulator::spawn(config).unwrap();
        emulator.set_fault(3, Fault { error: Some(1), temperature: Some(91.0), ..Fault::default() });
        emulator.set_fault(1, Fault { error: Some(0xB), ..Fault::default() });
        let interface = InterfaceConfig::Slcan {
            port: emulator.pty_path().into(),
            s7_bitrate: 800_000,
            serial_baud: 115_200,
            timestamps: false,
        };
        let mut transport = AnyTransport::open(&interface, 1_000_000).unwrap();
        let found = scan(&mut transport, 0..=8, Duration::from_millis(150)).unwrap();
        let ids: Vec<u16> = found.iter().map(|f| f.id).collect();
        assert_eq!(ids, [1, 2, 3, 4, 5], "{adapter:?}: {found:#?}");

        let FoundKind::Damiao { ctrl_mode, limits, models, .. } = &found[0].kind else { panic!("{:?}", found[0]) };
        assert_eq!(
            (*ctrl_mode, *limits, models.as_slice()),
            (Some(1), Some([12.5, 50.0, 10.0]), &[MotorModel::DmJ4310_48v][..])
        );
        assert_eq!((found[0].reply_id, found[0].fault), (0x11, FaultFlags::OVERHEAT));
        assert!(found[1].describe().contains("CTRL_MODE 2 (position-velocity)"), "{}", found[1].describe());
        assert!(found[1].describe().contains("dm4340"), "{}", found[1].describe());
        assert_eq!(
            (&found[2].kind, found[2].fault, found[2].temperature),
            (&FoundKind::Mit { len: 8 }, FaultFlags::OVERHEAT, Some(91.0))
        );
        assert_eq!(found[3].kind, FoundKind::Mit { len: 6 });
        assert_eq!(found[4].kind, FoundKind::Mit { len: 7 });
        // The Damiao motors were only asked (refresh, registers); the others were sent "exit
        // motor mode" and are torque-off.
        for id in 1..=5 {
            assert!(!emulator.motor(id).unwrap().enabled);
        }
        assert_eq!(emulator.motor(1).unwrap().command.kp, 0.0);
    }
}
