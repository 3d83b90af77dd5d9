//! Loads robot files and prints what they describe, or the error.
//!
//! `cargo run -p aplomb-description --example describe -- configs/op3.yaml [out.xml]`
//! (a second argument ending in `.xml` writes the MJCF export there, floating base + scene).

use aplomb_description::{load_robot, write_mjcf, MjcfOptions};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let export = args.iter().find(|a| a.ends_with(".xml") && args.len() > 1 && *a == args.last().unwrap()).cloned();
    let mut failed = false;
    for path in args.iter().filter(|a| Some(*a) != export.as_ref()) {
        match load_robot(path).and_then(|r| r.compile().map(|m| (r, m))) {
            Ok((robot, model)) => {
                println!(
                    "{path}: `{}`, {} bodies, {} joints, {:.6} kg, {} servos, {} soles, {} frames",
                    model.name,
                    model.nbody,
                    model.nq,
                    model.mass,
                    robot.servos.len(),
                    robot.soles.len(),
                    model.frame_name.len()
                );
                if let Some(out) = &export {
                    let options = MjcfOptions { floating_base: true, scene: true, ..Default::default() };
                    if let Err(e) = write_mjcf(&robot, out, &options) {
                        eprintln!("{e}");
                        failed = true;
                    }
                }
            }
            Err(e) => {
                eprintln!("{e}");
                failed = true;
            }
        }
    }
    std::process::exit(i32::from(failed));
}
