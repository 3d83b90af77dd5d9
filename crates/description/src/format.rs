//! The YAML robot format.
//!
//! A robot file describes one robot: either its kinematic tree inline (`links:`), or a
//! pointer to a URDF or MJCF file (`urdf:` / `mjcf:`) that supplies the tree. In both cases
//! it adds what URDF and MJCF lack: foot soles, servo parameters and named effector frames.
//! Every length is in m, every angle in rad, every mass in kg, inertia in kg·m², stiffness in
//! N·m/rad (N/m for prismatic joints), torque in N·m. Unknown keys are errors (a typo never
//! goes unnoticed).
//!
//! # Top level
//! | key | type | meaning |
//! |---|---|---|
//! | `name` | string | robot name; default: the file stem |
//! | `urdf` | path | a URDF file that supplies the tree, relative to this file |
//! | `mjcf` | path | an MJCF file that supplies the tree, relative to this file |
//! | `links` | map name → [link](#links) | the inline tree (in file order); with `urdf`/`mjcf`, extra links attached to the imported tree |
//! | `soles` | list of [soles](#soles) | contact polygons of the feet |
//! | `servos` | map joint name → [servo](#servos) | the servo driving each joint |
//! | `effectors` | map name → [effector](#effectors) | named frames fixed on bodies (hands, tool points) |
//!
//! At most one of `urdf` and `mjcf`; without either, `links` must hold the whole tree.
//!
//! # Links
//! Each key of `links` is a link (body) name. Exactly one link has no `parent`: the root,
//! fixed in the world at its joint's `origin`.
//!
//! | key | type | meaning |
//! |---|---|---|
//! | `parent` | string | parent link; absent for the root |
//! | `joint` | [joint](#joints) | the joint to the parent; default: fixed at the identity |
//! | `inertial` | [inertial](#inertials) | mass properties; default: massless |
//!
//! ## Joints
//! | key | type | meaning |
//! |---|---|---|
//! | `name` | string | joint name; default: the link name |
//! | `type` | `revolute` \| `prismatic` \| `fixed` | default `fixed` |
//! | `origin` | [pose](#poses) | the link frame in the parent frame at q = 0 (as URDF's joint origin); for the root, its placement in the world |
//! | `axis` | [x, y, z] | in the link frame; normalised; default [0, 0, 1] |
//! | `anchor` | [x, y, z] | a point of the axis in the link frame, m; default [0, 0, 0] (URDF joints always have 0; MJCF `joint/@pos`) |
//! | `limits` | [lower, upper] | rad or m; absent = unlimited |
//! | `velocity_limit` | number | rad/s or m/s, > 0 |
//! | `effort_limit` | number | N·m or N, > 0 |
//! | `damping` | number | N·m·s/rad, ≥ 0; default 0 |
//! | `armature` | number | reflected rotor inertia, kg·m², ≥ 0; default 0 |
//! | `friction` | number | Coulomb friction (MuJoCo `frictionloss`), N·m, ≥ 0; default 0 |
//!
//! The link frame moves as `parent_from_link · M(q)`, where `parent_from_link` is `origin`
//! and `M(q)` rotates by q about the line through `anchor` along `axis` (revolute) or
//! translates by q·axis (prismatic).
//!
//! ## Poses
//! `{xyz: [x, y, z], rpy: [roll, pitch, yaw]}` (URDF convention: R = Rz(yaw)·Ry(pitch)·Rx(roll))
//! or `{xyz: [x, y, z], quat: [w, x, y, z]}` (MuJoCo order, normalised). Both keys optional
//! (default zero / identity); `rpy` and `quat` together are an error.
//!
//! ## Inertials
//! | key | type | meaning |
//! |---|---|---|
//! | `mass` | number | kg, ≥ 0 |
//! | `com` | [x, y, z] | centre of mass in the link frame; default [0, 0, 0] |
//! | `inertia` | map or 3 × 3 list | about the centre of mass, link-frame axes: `{ixx, iyy, izz, ixy, ixz, iyz}` (absent products are 0) or `[[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]]`; default 0 (a point mass) |
//!
//! # Soles
//! A sole is the contact polygon of a foot, lying in a plane z = `z` of its link frame.
//!
//! | key | type | meaning |
//! |---|---|---|
//! | `name` | string | default: the link name |
//! | `body` | string | the link the sole is fixed on |
//! | `z` | number | height of the sole plane in the link frame, m; default 0 |
//! | `polygon` | list of [x, y] | at least 3 vertices in the link frame, m, in order around the polygon |
//!
//! # Servos
//! Each key of `servos` is the name of a moving joint. With `mjcf:`, the MJCF `<position>`
//! actuators already give a servo per actuated joint (bus `main`, id = 1 + actuator index,
//! backend `sim`, kp, torque limit from `forcerange`); an entry here overrides only the keys
//! it gives.
//!
//! | key | type | meaning |
//! |---|---|---|
//! | `backend` | `sim` \| `dynamixel` \| `can` \| `feetech` | default `sim` |
//! | `bus` | string | name of the bus the servo is on; default `main` |
//! | `id` | integer | servo id on its bus (required unless imported from MJCF); `feetech`: 0–253 |
//! | `model` | string | e.g. `XM430-W350`; default empty; `feetech`: required, one of `STS3215`, `STS3250`, `SM8512BL`, `SCS0009` |
//! | `kp` | number | position stiffness, N·m/rad, > 0 |
//! | `kv` | number | velocity gain (damping), N·m·s/rad, ≥ 0 |
//! | `torque_limit` | number | N·m, > 0 |
//! | `zero_offset` | number | servo angle at joint angle 0, rad; default 0 |
//! | `direction` | 1 \| -1 | sign between joint and servo angle; default 1 |
//! | `gear_ratio` | number | servo turns per joint turn, > 0; default 1 |
//!
//! servo angle = `zero_offset` + `direction` · `gear_ratio` · joint angle. Two servos on
//! the same bus never share an id (imported servos included).
//!
//! # Effectors
//! | key | type | meaning |
//! |---|---|---|
//! | `body` | string | the link the frame is fixed on |
//! | `position` | [x, y, z] | origin in the link frame; default [0, 0, 0] |
//! | `rpy` or `quat` | list | orientation as in [poses](#poses); default identity |
//!
//! Effectors also become frames of the [`ModelSpec`](aplomb_model::ModelSpec); one with the
//! name of an imported frame (an MJCF site, a URDF fixed link is a body, not a frame)
//! replaces it.
//!
//! # `contact_sensors`
//! Foot-sensor boards on a servo bus (see `aplomb_hal_dynamixel::contact_board` for the
//! register map). A list of:
//!
//! | key | type | meaning |
//! |---|---|---|
//! | `name` | string | for messages; default `board ID` |
//! | `backend` | `dynamixel` | the bus protocol |
//! | `bus`, `id` | string, 0–252 | where it answers; no servo of that bus may use the id |
//! | `soles` | list of sole names | channel `k` of the board measures `soles[k]` |
//!
//! With a board, the controller's support polygon is the hull of the measured contacts
//! (each placed at the measured pose of its foot) instead of the soles in support.
//!
//! # `buses`
//! Devices of a servo bus other than its servos, by bus name (the name the servos use):
//!
//! | key | type | meaning |
//! |---|---|---|
//! | `baud` | 1–10500000 | the bus's baud rate as the robot ships (a serial bus; `--baud` overrides it) |
//! | `opencr` | `{id, body}` | an OpenCR sub-controller (the ROBOTIS OP3's, id 200 as it ships): the servos of the bus get power only once it is told to switch it on, and its IMU gives the tilt of `body` (default: the first link, the trunk) |
//!
//! `id` is 0–252 and no servo or contact sensor of that bus may use it; the bus must be a
//! `dynamixel` one. With an OpenCR the Dynamixel backend writes its power switch before it
//! pings the servos and reads its IMU in every cycle; the controller then estimates the
//! trunk's tilt from it and sees a foot that rolls or lifts.
//!
//! # A complete example
//! ```yaml
//! name: tiny_biped_leg
//! links:
//!   pelvis:
//!     joint: {origin: {xyz: [0, 0, 0.3]}}   # the root, 0.3 m above the world origin
//!     inertial: {mass: 1.0, inertia: {ixx: 0.002, iyy: 0.002, izz: 0.002}}
//!   thigh:
//!     parent: pelvis
//!     joint:
//!       name: hip_pitch
//!       type: revolute
//!       origin: {xyz: [0, 0.05, 0], rpy: [0, 0, 0]}
//!       axis: [0, 1, 0]
//!       limits: [-1.5, 1.5]
//!       velocity_limit: 6.0
//!       effort_limit: 5.0
//!       damping: 0.1
//!       armature: 0.01
//!       friction: 0.02
//!     inertial:
//!       mass: 0.3
//!       com: [0, 0, -0.06]
//!       inertia: [[3e-4, 0, 0], [0, 3e-4, 0], [0, 0, 1e-4]]
//!   foot:
//!     parent: thigh
//!     joint: {name: knee, type: revolute, origin: {xyz: [0, 0, -0.12], quat: [1, 0, 0, 0]}, axis: [0, 1, 0], limits: [0, 2.5]}
//!     inertial: {mass: 0.1, com: [0.01, 0, -0.02], inertia: {ixx: 5e-5, iyy: 5e-5, izz: 5e-5}}
//! soles:
//!   - name: sole
//!     body: foot
//!     z: -0.03
//!     polygon: [[0.06, 0.03], [-0.03, 0.03], [-0.03, -0.03], [0.06, -0.03]]
//! servos:
//!   hip_pitch: {backend: dynamixel, bus: leg, id: 1, model: XM430-W350, kp: 21.1, kv: 1.0, torque_limit: 4.1, zero_offset: 0.0, direction: 1, gear_ratio: 1.0}
//!   knee: {backend: dynamixel, bus: leg, id: 2, model: XM430-W350, kp: 21.1, torque_limit: 4.1, direction: -1}
//! effectors:
//!   toe: {body: foot, position: [0.06, 0, -0.03]}
//!   ankle_frame: {body: foot, rpy: [0, 0, 1.5707963]}
//! contact_sensors:
//!   - {name: foot board, backend: dynamixel, bus: leg, id: 200, soles: [sole]}
//! ```
//!
//! A file that points at an MJCF model and adds soles and bus addresses:
//! ```yaml
//! name: op3
//! mjcf: ../shared/models/robotis_op3/op3_nomesh.xml
//! soles:
//!   - {name: left, body: l_ank_roll_link, z: -0.0305, polygon: [[0.06, 0.04], [-0.06, 0.04], [-0.06, -0.04], [0.06, -0.04]]}
//! servos:
//!   l_knee: {backend: dynamixel, bus: legs, id: 10}
//! ```
//!
//! # Errors
//! Every error names the file, the line and column, the field path
//! (`links.foo.inertial.mass`, `servos.knee.direction`, `soles[0].body`) and what was
//! expected and what was found. Lines of a well-formed file are located from the block
//! layout; keys written inside a flow mapping (`{...}`) are located at their enclosing key.
