//! Times aplomb's kinematics set — forward kinematics, centre of mass, three body Jacobians
//! (6 × nq) and the CoM Jacobian (3 × nq) — on a robot file, and prints one JSON line:
//! `{"nq":…, "median_us":…, "min_us":…, "reps":…, "inner":…, "joints":[…], "com_from_root":[…],
//! "jac_norms":[…], "com_jac_norm":…}` (the CoM relative to the root body's origin, in m; the
//! Frobenius norms of the Jacobians, which do not depend on the column order).
//!
//! `aplomb-kinematics-peer FILE BODY1,BODY2,BODY3 [REPS] [INNER]`: REPS timed blocks of INNER
//! sets each (defaults 2000 and 100); the median and minimum are per set, in µs. The `q` is
//! `0.1 · sin(j)` for joint `j`, as in the model crate's benchmarks, unless `--q a,b,…` follows.

use aplomb_description::load_robot;
use aplomb_model::*;
use nalgebra::{Matrix3xX, Matrix6xX};
use std::hint::black_box;
use std::time::Instant;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.len() < 3 {
        eprintln!("usage: {} FILE BODY1,BODY2,BODY3 [REPS] [INNER] [--q a,b,...]", args[0]);
        std::process::exit(2);
    }
    let robot = load_robot(&args[1]).unwrap_or_else(|e| panic!("{}: {e}", args[1]));
    let model = robot.compile().unwrap_or_else(|e| panic!("{}: {e}", args[1]));
    let bodies: Vec<BodyId> = args[2]
        .split(',')
        .map(|name| model.body(name).unwrap_or_else(|| panic!("{}: no body `{name}`", args[1])))
        .collect();
    let positional: Vec<&String> = args[3..].iter().take_while(|a| !a.starts_with("--")).collect();
    let reps: usize = positional.first().map_or(2000, |s| s.parse().expect("REPS is a count"));
    let inner: usize = positional.get(1).map_or(100, |s| s.parse().expect("INNER is a count"));
    let q: Vec<f64> = match args.iter().position(|a| a == "--q") {
        Some(k) => args[k + 1].split(',').map(|x| x.parse().expect("q entries are numbers")).collect(),
        None => (0..model.nq).map(|j| 0.1 * (j as f64).sin()).collect(),
    };
    assert_eq!(q.len(), model.nq, "q has {} entries, the model has nq = {}", q.len(), model.nq);

    let mut data = Data::new(&model);
    let mut jac: Vec<Matrix6xX<f64>> = bodies.iter().map(|_| Matrix6xX::zeros(model.nq)).collect();
    let mut jac_com = Matrix3xX::zeros(model.nq);
    let mut set = |data: &mut Data| {
        forward_kinematics(&model, data, black_box(&q));
        center_of_mass(&model, data);
        for (out, &body) in jac.iter_mut().zip(&bodies) {
            body_jacobian(&model, data, body, out);
        }
        com_jacobian(&model, data, &mut jac_com);
        black_box(&jac_com);
    };
    for _ in 0..reps.min(200) * inner {
        set(&mut data); // warm-up
    }
    let mut per_set: Vec<f64> = (0..reps)
        .map(|_| {
            let start = Instant::now();
            for _ in 0..inner {
                set(&mut data);
            }
            start.elapsed().as_secs_f64() * 1e6 / inner as f64
        })
        .collect();
    per_set.sort_by(f64::total_cmp);
    // the results once more, for the caller's cross-check against the peers
    set(&mut data);
    let norms: Vec<String> = jac.iter().map(|j| format!("{:.17e}", j.norm())).collect();
    let joints: Vec<String> = model.joint_name.iter().map(|n| format!("\"{n}\"")).collect();
    let com = data.com - data.body_position[0];
    println!(
        "{{\"nq\":{},\"median_us\":{:.4},\"min_us\":{:.4},\"reps\":{reps},\"inner\":{inner},\"joints\":[{}],\"com_from_root\":[{:.17e},{:.17e},{:.17e}],\"jac_norms\":[{}],\"com_jac_norm\":{:.17e}}}",
        model.nq,
        per_set[reps / 2],
        per_set[0],
        joints.join(","),
        com.x,
        com.y,
        com.z,
        norms.join(","),
        jac_com.norm()
    );
}
