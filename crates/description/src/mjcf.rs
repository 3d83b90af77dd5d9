//! MJCF import: the kinematic and inertial subset of a MuJoCo model.

use std::cell::RefCell;
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use aplomb_model::{
    forward_kinematics, point_jacobian, BodySpec, Data, FrameSpec, Inertial, JointKind, JointSpec, ModelSpec,
    SourceSpan,
};
use nalgebra::{DMatrix, Isometry3, Matrix3, Matrix6xX, Translation3, UnitQuaternion, Vector3};
use roxmltree::{Document, Node};

use crate::error::{DescriptionError, ErrorKind};
use crate::mesh::{MeshInertia, MeshProperties, MeshTransform, Triangles};
use crate::robot::{Geom, Robot, Servo, Shape, Warning};
use crate::rotation::{from_axis_angle, from_euler_seq, from_wxyz, from_xyaxes, from_zaxis};

/// One file of the model: its display name, its directory and its text.
struct Source {
    name: String,
    dir: PathBuf,
    text: String,
}

/// Reads `text` and, recursively, every file it includes.
fn gather(
    sources: &mut Vec<Source>,
    includes: &mut HashMap<(usize, usize), usize>,
    index: usize,
    depth: usize,
) -> Result<(), DescriptionError> {
    let (name, dir) = (sources[index].name.clone(), sources[index].dir.clone());
    let text = sources[index].text.clone();
    let doc = parse(&text, &name)?;
    for node in doc.descendants().filter(|n| n.has_tag_name("include")) {
        let span = pos_span(&doc, node.range().start);
        let Some(file) = node.attribute("file") else {
            return Err(DescriptionError::invalid(
                &name,
                span,
                "include@file",
                "expected a `file` attribute, found none",
            ));
        };
        if depth > 16 {
            return Err(DescriptionError::invalid(
                &name,
                span,
                "include@file",
                "expected includes nested at most 16 deep, found deeper (a cycle?)",
            ));
        }
        let path = dir.join(file);
        let child_text = std::fs::read_to_string(&path).map_err(|e| {
            DescriptionError::new(
                ErrorKind::Io,
                &name,
                span.clone(),
                "include@file",
                format!("cannot read included file `{}`: {e}", path.display()),
            )
        })?;
        sources.push(Source {
            name: path.display().to_string(),
            dir: path.parent().map(Path::to_owned).unwrap_or_default(),
            text: child_text,
        });
        let child = sources.len() - 1;
        includes.insert((index, node.range().start), child);
        gather(sources, includes, child, depth + 1)?;
    }
    Ok(())
}

fn parse<'a>(text: &'a str, name: &str) -> Result<Document<'a>, DescriptionError> {
    let doc = Document::parse(text).map_err(|e| {
        let p = e.pos();
        DescriptionError::new(
            ErrorKind::Syntax,
            name,
            Some(SourceSpan { line: p.row as usize, column: p.col as usize }),
            "",
            format!("malformed XML: {e}"),
        )
    })?;
    crate::check_depth(&doc, name)?;
    Ok(doc)
}

fn pos_span(doc: &Document, pos: usize) -> Option<SourceSpan> {
    let p = doc.text_pos_at(pos);
    Some(SourceSpan { line: p.row as usize, column: p.col as usize })
}

pub(crate) fn load_file(path: &Path) -> Result<Robot, DescriptionError> {
    let text = crate::robot::read_text(path)?;
    load_str(&text, &path.display().to_string(), path.parent().unwrap_or(Path::new(".")))
}

pub(crate) fn load_str(text: &str, file: &str, base: &Path) -> Result<Robot, DescriptionError> {
    let mut sources = vec![Source { name: file.to_owned(), dir: base.to_owned(), text: text.to_owned() }];
    let mut includes = HashMap::new();
    gather(&mut sources, &mut includes, 0, 0)?;
    let docs: Vec<Document> = sources.iter().map(|s| parse(&s.text, &s.name)).collect::<Result<_, _>>()?;
    let mut mj = Mj {
        docs: &docs,
        sources: &sources,
        includes,
        degree: true,
        eulerseq: "xyz".into(),
        autolimits: true,
        inertia_from_geom: GeomInertia::Auto,
        defaults: HashMap::new(),
        actuator_defaults: HashMap::new(),
        spec: ModelSpec { source_file: Some(file.to_owned()), ..Default::default() },
        origins: Vec::new(),
        unnamed: 0,
        meshdir: String::new(),
        strippath: false,
        fitaabb: false,
        inertia_groups: [0.0, 5.0],
        settotalmass: None,
        boundmass: 0.0,
        boundinertia: 0.0,
        meshes: HashMap::new(),
        mesh_cache: RefCell::new(HashMap::new()),
        warnings: RefCell::new(Vec::new()),
        geoms: Vec::new(),
        floating_root: false,
        carriers: Default::default(),
    };
    mj.run()
}

#[derive(Clone, Copy, PartialEq)]
enum GeomInertia {
    Auto,
    Always,
    Never,
}

/// An element of one of the files.
#[derive(Clone, Copy)]
struct El<'a> {
    node: Node<'a, 'a>,
    doc: usize,
}

impl<'a> El<'a> {
    fn tag(&self) -> &'a str {
        self.node.tag_name().name()
    }
    fn own(&self, name: &str) -> Option<Attr<'a>> {
        let a = self.node.attribute_node(name)?;
        Some(Attr { value: a.value(), doc: self.doc, pos: a.range_value().start })
    }
}

/// An attribute value and where it was written (on the element or in a default class).
#[derive(Clone, Copy)]
struct Attr<'a> {
    value: &'a str,
    doc: usize,
    pos: usize,
}

type ClassDefaults<'a> = HashMap<String, HashMap<String, Attr<'a>>>;

/// Where each body of the spec came from, to point compile errors at the right element.
struct Origin<'a> {
    body: El<'a>,
    joint: Option<El<'a>>,
    inertial: Option<El<'a>>,
}

struct Mj<'a> {
    docs: &'a [Document<'a>],
    sources: &'a [Source],
    includes: HashMap<(usize, usize), usize>,
    degree: bool,
    eulerseq: String,
    autolimits: bool,
    inertia_from_geom: GeomInertia,
    defaults: HashMap<String, ClassDefaults<'a>>,
    actuator_defaults: HashMap<String, ActuatorParams>,
    spec: ModelSpec,
    origins: Vec<Origin<'a>>,
    unnamed: usize,
    meshdir: String,
    strippath: bool,
    fitaabb: bool,
    inertia_groups: [f64; 2],
    settotalmass: Option<(f64, Attr<'a>)>,
    boundmass: f64,
    boundinertia: f64,
    meshes: HashMap<String, MeshAsset<'a>>,
    mesh_cache: RefCell<HashMap<String, Result<MeshProperties, String>>>,
    warnings: RefCell<Vec<Warning>>,
    geoms: Vec<Geom>,
    /// the root of the tree had a free joint (for the reflected inertia of `dampratio`)
    floating_root: bool,
    /// the massless joint carriers made of a body with several joints (not MJCF bodies)
    carriers: std::collections::HashSet<String>,
}

/// A `<mesh>` asset.
struct MeshAsset<'a> {
    el: El<'a>,
    file: Option<PathBuf>,
    inline: Option<Triangles>,
    transform: MeshTransform,
    inertia: MeshInertia,
}

/// A geom resolved: its frame in the body frame, its primitive shape (with `shellinertia`) or
/// its mesh, and its volume (area for shells) at unit density.
struct ResolvedGeom {
    /// the geom frame as written (for a mesh: the frame of the mesh's transformed vertices)
    placement: Isometry3<f64>,
    shape: Option<(Shape, bool)>,
    volume: f64,
    /// the frame of the mass properties: the primitive's own frame, or the mesh's centre of
    /// mass and principal axes
    center: Isometry3<f64>,
    mesh: Option<MeshProperties>,
    mesh_file: Option<(Option<PathBuf>, MeshTransform)>,
}

/// The actuator parameters that MuJoCo keeps per default class and per actuator (the first
/// three of `gainprm` and `biasprm` are enough for the kinds imported).
#[derive(Clone, Debug)]
struct ActuatorParams {
    gaintype: String,
    biastype: String,
    dyntype: String,
    gainprm: [f64; 3],
    biasprm: [f64; 3],
    forcerange: Option<[f64; 2]>,
    forcelimited: Option<bool>,
    ctrlrange: Option<[f64; 2]>,
    ctrllimited: Option<bool>,
    gear: f64,
    inheritrange: f64,
}

impl Default for ActuatorParams {
    fn default() -> Self {
        Self {
            gaintype: "fixed".into(),
            biastype: "none".into(),
            dyntype: "none".into(),
            gainprm: [1.0, 0.0, 0.0],
            biasprm: [0.0; 3],
            forcerange: None,
            forcelimited: None,
            ctrlrange: None,
            ctrllimited: None,
            gear: 1.0,
            inheritrange: 0.0,
        }
    }
}

const ACTUATOR_TAGS: &[&str] = &[
    "general",
    "motor",
    "position",
    "velocity",
    "intvelocity",
    "damper",
    "cylinder",
    "muscle",
    "adhesion",
    "pid",
    "dcmotor",
    "orientation",
];

/// `body[b]/geom[name]`, or `geom[line L]` for an unnamed geom.
fn geom_path(g: El, body_path: &str) -> String {
    match g.own("name") {
        Some(a) => format!("{body_path}/geom[{}]", a.value),
        None => format!("{body_path}/geom"),
    }
}

/// Principal moments of a primitive of `mass` about its centre, in its own frame (MuJoCo's
/// formulas, solid or shell).
fn primitive_inertia(shape: &Shape, shell: bool, m: f64) -> Matrix3<f64> {
    let d = match *shape {
        Shape::Sphere { radius: r } => Vector3::repeat(if shell { 2.0 / 3.0 } else { 0.4 } * m * r * r),
        Shape::Box { half: h } => {
            let (x, y, z) = (4.0 * h.x * h.x, 4.0 * h.y * h.y, 4.0 * h.z * h.z);
            if shell {
                let (lx, ly, lz) = (2.0 * h.x, 2.0 * h.y, 2.0 * h.z);
                let (s0, s1, s2) = (h.x * h.x, h.y * h.y, h.z * h.z);
                let (a0, a1, a2) = (lx * ly, ly * lz, lz * lx);
                let total = 2.0 * (a0 + a1 + a2);
                let (m0, m1, m2) = (m * a0 / total, m * a1 / total, m * a2 / total);
                let ix = m0 * ly * ly / 12.0 + m1 * (ly * ly + lz * lz) / 12.0 + m2 * lz * lz / 12.0;
                let iy = m0 * lx * lx / 12.0 + m1 * lz * lz / 12.0 + m2 * (lx * lx + lz * lz) / 12.0;
                let iz = m0 * (lx * lx + ly * ly) / 12.0 + m1 * ly * ly / 12.0 + m2 * lx * lx / 12.0;
                Vector3::new(
                    2.0 * (m0 * s2 + m2 * s1) + 2.0 * ix,
                    2.0 * (m0 * s2 + m1 * s0) + 2.0 * iy,
                    2.0 * (m1 * s0 + m2 * s1) + 2.0 * iz,
                )
            } else {
                Vector3::new(m * (y + z) / 12.0, m * (x + z) / 12.0, m * (x + y) / 12.0)
            }
        }
        Shape::Ellipsoid { radii: r } if shell => {
            // MuJoCo's approximation: the difference of two solid ellipsoids 1e-6 m apart
            let e = Vector3::repeat(1e-6) + r;
            let (va, vb) = (r.x * r.y * r.z, e.x * e.y * e.z);
            let density = m / (vb - va);
            let solid = |v: f64, q: Vector3<f64>| {
                let mm = v * density;
                Vector3::new(
                    mm * (q.y * q.y + q.z * q.z) / 5.0,
                    mm * (q.x * q.x + q.z * q.z) / 5.0,
                    mm * (q.x * q.x + q.y * q.y) / 5.0,
                )
            };
            solid(vb, e) - solid(va, r)
        }
        Shape::Ellipsoid { radii: r } => Vector3::new(
            m * (r.y * r.y + r.z * r.z) / 5.0,
            m * (r.x * r.x + r.z * r.z) / 5.0,
            m * (r.x * r.x + r.y * r.y) / 5.0,
        ),
        Shape::Cylinder { radius: r, half_length: hl } => {
            let h = 2.0 * hl;
            if shell {
                let pi = std::f64::consts::PI;
                let (disk, side) = (pi * r * r, 2.0 * pi * r * h);
                let md = m * disk / (2.0 * disk + side);
                let mc = m - 2.0 * md;
                let perp = mc * (6.0 * r * r + h * h) / 12.0 + 2.0 * (md * r * r / 4.0 + md * hl * hl);
                Vector3::new(perp, perp, mc * r * r + 2.0 * md * r * r / 2.0)
            } else {
                let perp = m * (3.0 * r * r + h * h) / 12.0;
                Vector3::new(perp, perp, m * r * r / 2.0)
            }
        }
        Shape::Capsule { radius: r, half_length: hl } => {
            let h = 2.0 * hl;
            if shell {
                let pi = std::f64::consts::PI;
                let (sphere, side) = (4.0 * pi * r * r, 2.0 * pi * r * h);
                let ms = m * sphere / (sphere + side);
                let mc = m - ms;
                let (com, pos) = (r / 2.0, hl + r / 2.0);
                let perp = mc * (6.0 * r * r + h * h) / 12.0 + 2.0 * ms * r * r / 3.0 + ms * (pos * pos - com * com);
                Vector3::new(perp, perp, mc * r * r + 2.0 * ms * r * r / 3.0)
            } else {
                let ms = m * 4.0 * r / (4.0 * r + 3.0 * h);
                let mc = m - ms;
                let perp =
                    mc * (3.0 * r * r + h * h) / 12.0 + 2.0 * ms * r * r / 5.0 + ms * h * (3.0 * r + 2.0 * h) / 8.0;
                Vector3::new(perp, perp, mc * r * r / 2.0 + 2.0 * ms * r * r / 5.0)
            }
        }
        Shape::Mesh { .. } => Vector3::zeros(),
    };
    Matrix3::from_diagonal(&d)
}

/// The mass of a geom: mass, centre, rotation of its principal frame, principal moments.
type GeomMass = (f64, Vector3<f64>, Matrix3<f64>, Vector3<f64>);

type Res<T> = Result<T, DescriptionError>;

impl<'a> Mj<'a> {
    // ---- errors ----
    fn span_of(&self, doc: usize, pos: usize) -> Option<SourceSpan> {
        pos_span(&self.docs[doc], pos)
    }
    /// The span recorded in the spec: only for elements of the main file, the one
    /// `ModelSpec::source_file` names (errors found here name the included file themselves).
    fn spec_span(&self, el: El) -> Option<SourceSpan> {
        if el.doc == 0 {
            self.span_of(el.doc, el.node.range().start)
        } else {
            None
        }
    }
    fn err_el(&self, el: El, path: &str, message: impl Into<String>) -> DescriptionError {
        DescriptionError::invalid(
            &self.sources[el.doc].name,
            self.span_of(el.doc, el.node.range().start),
            path,
            message,
        )
    }
    fn err_attr(&self, a: Attr, path: &str, message: impl Into<String>) -> DescriptionError {
        DescriptionError::invalid(&self.sources[a.doc].name, self.span_of(a.doc, a.pos), path, message)
    }
    fn unsupported(&self, el: El, path: &str, message: impl Into<String>) -> DescriptionError {
        DescriptionError { kind: ErrorKind::Unsupported, ..self.err_el(el, path, message) }
    }

    // ---- tree walking, with includes expanded ----
    fn children(&self, el: El<'a>) -> Vec<El<'a>> {
        let mut out = Vec::new();
        for node in el.node.children().filter(|n| n.is_element()) {
            if node.has_tag_name("include") {
                if let Some(&doc) = self.includes.get(&(el.doc, node.range().start)) {
                    let root = El { node: self.docs[doc].root_element(), doc };
                    out.extend(self.children(root));
                }
            } else {
                out.push(El { node, doc: el.doc });
            }
        }
        out
    }

    /// `name` on `el`, else from its default class.
    fn get(&self, el: El<'a>, class: &str, name: &str) -> Option<Attr<'a>> {
        el.own(name).or_else(|| self.defaults.get(class)?.get(el.tag())?.get(name).copied())
    }

    fn class_of(&self, el: El<'a>, inherited: &str) -> Res<String> {
        match el.own("class") {
            Some(a) if !self.defaults.contains_key(a.value) => Err(self.err_attr(
                a,
                &format!("{}@class", el.tag()),
                format!("expected a default class, found `{}`, which no <default> defines", a.value),
            )),
            Some(a) => Ok(a.value.to_owned()),
            None => Ok(inherited.to_owned()),
        }
    }

    // ---- numbers ----
    fn numbers(&self, a: Attr, path: &str) -> Res<Vec<f64>> {
        a.value
            .split_whitespace()
            .map(|t| {
                t.parse::<f64>()
                    .ok()
                    .filter(|x| x.is_finite())
                    .ok_or_else(|| self.err_attr(a, path, format!("expected a number, found `{t}`")))
            })
            .collect()
    }
    fn fixed<const N: usize>(&self, a: Attr, path: &str) -> Res<[f64; N]> {
        let v = self.numbers(a, path)?;
        v.as_slice()
            .try_into()
            .map_err(|_| self.err_attr(a, path, format!("expected {N} numbers, found {} (`{}`)", v.len(), a.value)))
    }
    fn number(&self, el: El<'a>, class: &str, name: &str, path: &str, default: f64) -> Res<f64> {
        match self.get(el, class, name) {
            Some(a) => Ok(self.fixed::<1>(a, &format!("{path}@{name}"))?[0]),
            None => Ok(default),
        }
    }
    fn angle(&self, x: f64) -> f64 {
        if self.degree {
            x.to_radians()
        } else {
            x
        }
    }
    fn flag(&self, el: El<'a>, class: &str, name: &str, path: &str) -> Res<Option<bool>> {
        match self.get(el, class, name) {
            None => Ok(None),
            Some(a) => match a.value {
                "true" => Ok(Some(true)),
                "false" => Ok(Some(false)),
                "auto" => Ok(None),
                other => Err(self.err_attr(
                    a,
                    &format!("{path}@{name}"),
                    format!("expected `true`, `false` or `auto`, found `{other}`"),
                )),
            },
        }
    }

    /// `pos` and one of `quat`, `axisangle`, `euler`, `xyaxes`, `zaxis` of `el`.
    fn pose(&self, el: El<'a>, class: &str, path: &str) -> Res<Isometry3<f64>> {
        let pos = match self.get(el, class, "pos") {
            Some(a) => self.fixed::<3>(a, &format!("{path}@pos"))?,
            None => [0.0; 3],
        };
        let forms = ["quat", "axisangle", "euler", "xyaxes", "zaxis"];
        let given: Vec<(&str, Attr)> = forms.iter().filter_map(|&f| el.own(f).map(|a| (f, a))).collect();
        let given = if given.is_empty() {
            forms.iter().filter_map(|&f| self.get(el, class, f).map(|a| (f, a))).take(1).collect()
        } else {
            given
        };
        if given.len() > 1 {
            return Err(self.err_attr(
                given[1].1,
                &format!("{path}@{}", given[1].0),
                format!("expected one orientation, found both `{}` and `{}`", given[0].0, given[1].0),
            ));
        }
        let rot = match given.first() {
            None => UnitQuaternion::identity(),
            Some(&(form, a)) => {
                let p = format!("{path}@{form}");
                let bad = || self.err_attr(a, &p, format!("expected a non-degenerate `{form}`, found `{}`", a.value));
                match form {
                    "quat" => from_wxyz(self.fixed::<4>(a, &p)?).ok_or_else(bad)?,
                    "axisangle" => {
                        let v = self.fixed::<4>(a, &p)?;
                        from_axis_angle(Vector3::new(v[0], v[1], v[2]), self.angle(v[3])).ok_or_else(bad)?
                    }
                    "euler" => {
                        let v = self.fixed::<3>(a, &p)?;
                        from_euler_seq([self.angle(v[0]), self.angle(v[1]), self.angle(v[2])], &self.eulerseq)
                            .ok_or_else(bad)?
                    }
                    "xyaxes" => from_xyaxes(self.fixed::<6>(a, &p)?).ok_or_else(bad)?,
                    _ => from_zaxis(self.fixed::<3>(a, &p)?).ok_or_else(bad)?,
                }
            }
        };
        Ok(Isometry3::from_parts(Translation3::new(pos[0], pos[1], pos[2]), rot))
    }

    // ---- the model ----
    fn run(&mut self) -> Res<Robot> {
        let root = El { node: self.docs[0].root_element(), doc: 0 };
        if root.tag() != "mujoco" {
            return Err(self.err_el(root, "", format!("expected a <mujoco> root element, found <{}>", root.tag())));
        }
        self.spec.name = root.own("model").map_or("robot".into(), |a| a.value.to_owned());
        let top = self.children(root);
        for el in top.iter().filter(|e| e.tag() == "compiler") {
            self.compiler(*el)?;
        }
        self.defaults.insert("main".into(), HashMap::new());
        self.actuator_defaults.insert("main".into(), ActuatorParams::default());
        for el in top.iter().filter(|e| e.tag() == "default") {
            self.default_class(*el, None)?;
        }
        for el in top.iter().filter(|e| e.tag() == "asset") {
            self.assets(*el)?;
        }
        self.ignored_sections(&top);
        let worldbodies: Vec<El> = top.iter().copied().filter(|e| e.tag() == "worldbody").collect();
        let mut top_bodies = Vec::new();
        let mut world_sites = Vec::new();
        for wb in &worldbodies {
            self.collect_top(*wb, Isometry3::identity(), "main", &mut top_bodies, &mut world_sites)?;
        }
        if top_bodies.is_empty() {
            let at = worldbodies.first().copied().unwrap_or(root);
            return Err(self.err_el(at, "worldbody", "expected at least one <body> in <worldbody>, found none"));
        }
        // a single top-level body without moving joints is the root; otherwise an implicit world
        let single_fixed = top_bodies.len() == 1 && {
            let (el, _, class) = &top_bodies[0];
            self.children(*el).iter().all(|c| match c.tag() {
                "freejoint" => true,
                "joint" => self
                    .get(*c, &self.class_of(*c, class).unwrap_or_default(), "type")
                    .is_some_and(|t| t.value == "free"),
                _ => true,
            })
        };
        let world_name = if single_fixed { None } else { Some("world".to_owned()) };
        if let Some(w) = &world_name {
            self.spec.bodies.push(BodySpec::fixed(w, None, Isometry3::identity()));
            self.origins.push(Origin { body: worldbodies[0], joint: None, inertial: None });
        }
        for (el, frame, class) in top_bodies {
            self.body(el, world_name.as_deref(), frame, &class)?;
        }
        // sites on the world become frames of the root
        let root_name = self.spec.bodies[0].name.clone();
        let root_from_world = self.spec.bodies[0].parent_from_body.inverse();
        for (name, world_from_site, span) in world_sites {
            self.spec.frames.push(FrameSpec {
                name,
                body: root_name.clone(),
                body_from_frame: root_from_world * world_from_site,
                source: span,
            });
        }
        self.bound_and_scale_masses();
        let servos = self.actuators(&top)?;
        self.check()?;
        Ok(Robot {
            spec: std::mem::take(&mut self.spec),
            servos,
            geoms: std::mem::take(&mut self.geoms),
            warnings: std::mem::take(&mut *self.warnings.borrow_mut()),
            ..Default::default()
        })
    }

    /// The `<mesh>` assets of an `<asset>` section.
    fn assets(&mut self, el: El<'a>) -> Res<()> {
        for m in self.children(el).into_iter().filter(|c| c.tag() == "mesh") {
            let class = self.class_of(m, "main")?;
            let file = m.own("file").map(|a| a.value.to_owned());
            let name = match (m.own("name"), &file) {
                (Some(a), _) => a.value.to_owned(),
                (None, Some(f)) => Path::new(f).file_stem().map_or(f.clone(), |s| s.to_string_lossy().into_owned()),
                (None, None) => {
                    return Err(self.err_el(m, "asset/mesh@name", "expected a `name` or a `file`, found neither"))
                }
            };
            let path = format!("asset/mesh[{name}]");
            let triple = |attr: &str, default: [f64; 3]| -> Res<[f64; 3]> {
                match self.get(m, &class, attr) {
                    Some(a) => self.fixed::<3>(a, &format!("{path}@{attr}")),
                    None => Ok(default),
                }
            };
            let refquat = match self.get(m, &class, "refquat") {
                Some(a) => self.fixed::<4>(a, &format!("{path}@refquat"))?,
                None => [1.0, 0.0, 0.0, 0.0],
            };
            let transform =
                MeshTransform { scale: triple("scale", [1.0; 3])?, refpos: triple("refpos", [0.0; 3])?, refquat };
            let inertia = match self.get(m, &class, "inertia") {
                None => MeshInertia::Legacy,
                Some(a) => MeshInertia::parse(a.value).ok_or_else(|| {
                    self.err_attr(
                        a,
                        &format!("{path}@inertia"),
                        format!("expected `legacy`, `exact`, `shell` or `convex`, found `{}`", a.value),
                    )
                })?,
            };
            let inline = match m.own("vertex") {
                None => None,
                Some(v) => {
                    let coords = self.numbers(v, &format!("{path}@vertex"))?;
                    let face: Vec<f64> = match m.own("face") {
                        Some(f) => self.numbers(f, &format!("{path}@face"))?,
                        None => Vec::new(),
                    };
                    Some(Triangles {
                        vertices: coords.chunks_exact(3).map(|c| [c[0] as f32, c[1] as f32, c[2] as f32]).collect(),
                        faces: face.chunks_exact(3).map(|c| [c[0] as usize, c[1] as usize, c[2] as usize]).collect(),
                    })
                }
            };
            let file = file.map(|f| {
                let f = if self.strippath {
                    Path::new(&f).file_name().map_or(f.clone(), |n| n.to_string_lossy().into_owned())
                } else {
                    f
                };
                let f = Path::new(&f);
                if f.is_absolute() {
                    f.to_owned()
                } else if Path::new(&self.meshdir).is_absolute() {
                    Path::new(&self.meshdir).join(f)
                } else {
                    self.sources[0].dir.join(&self.meshdir).join(f)
                }
            });
            self.meshes.insert(name, MeshAsset { el: m, file, inline, transform, inertia });
        }
        Ok(())
    }

    /// Warnings for the top-level sections that change the physics and are not imported.
    fn ignored_sections(&self, top: &[El<'a>]) {
        for el in top {
            let what = match el.tag() {
                "equality" => {
                    "equality constraints (coupled or welded joints) are ignored: each joint moves on its own"
                }
                "tendon" => "tendons are ignored (with their springs, limits and the actuators on them)",
                "contact" => continue,
                "option"
                    if el.own("gravity").is_some_and(|g| {
                        g.value.split_whitespace().map(|t| t.parse::<f64>().unwrap_or(f64::NAN)).ne([0.0, 0.0, -9.81])
                    }) =>
                {
                    "`gravity` is ignored: aplomb uses (0, 0, −9.81) m/s²"
                }
                _ => continue,
            };
            for child in self.children(*el) {
                self.warn(child, &format!("{}/{}", el.tag(), child.tag()), what);
            }
            if el.tag() == "option" {
                self.warn(*el, "option@gravity", what);
            }
        }
    }

    /// MuJoCo's `boundmass` and `boundinertia`, then `settotalmass` (last, as MuJoCo does).
    fn bound_and_scale_masses(&mut self) {
        let world =
            self.spec.bodies.first().filter(|b| b.name == "world" && b.parent.is_none()).map(|b| b.name.clone());
        let carriers = &self.carriers;
        let is_world = |b: &BodySpec| Some(&b.name) == world.as_ref() || carriers.contains(&b.name);
        if self.boundmass > 0.0 || self.boundinertia > 0.0 {
            for b in self.spec.bodies.iter_mut().filter(|b| !is_world(b)) {
                b.inertial.mass = b.inertial.mass.max(self.boundmass);
                if self.boundinertia > 0.0 {
                    let eig = nalgebra::SymmetricEigen::new(b.inertial.inertia);
                    let d = eig.eigenvalues.map(|x| x.max(self.boundinertia));
                    b.inertial.inertia = eig.eigenvectors * Matrix3::from_diagonal(&d) * eig.eigenvectors.transpose();
                }
            }
        }
        if let Some((total, attr)) = self.settotalmass {
            let mass: f64 = self.spec.bodies.iter().filter(|b| !is_world(b)).map(|b| b.inertial.mass).sum();
            if mass > 0.0 {
                let k = total / mass;
                for b in self.spec.bodies.iter_mut().filter(|b| !is_world(b)) {
                    b.inertial.mass *= k;
                    b.inertial.inertia *= k;
                }
            }
            self.warnings.borrow_mut().push(Warning {
                file: self.sources[attr.doc].name.clone(),
                span: self.span_of(attr.doc, attr.pos),
                path: "compiler@settotalmass".into(),
                message: format!(
                    "applied: every mass and inertia scaled by {:.6} to a total of {total} kg (deprecated in MuJoCo)",
                    if mass > 0.0 { total / mass } else { 1.0 }
                ),
            });
        }
    }

    fn compiler(&mut self, el: El<'a>) -> Res<()> {
        if let Some(a) = el.own("angle") {
            self.degree = match a.value {
                "degree" => true,
                "radian" => false,
                other => {
                    return Err(self.err_attr(
                        a,
                        "compiler@angle",
                        format!("expected `degree` or `radian`, found `{other}`"),
                    ))
                }
            };
        }
        if let Some(a) = el.own("eulerseq") {
            if a.value.len() != 3 || !a.value.chars().all(|c| "xyzXYZ".contains(c)) {
                return Err(self.err_attr(
                    a,
                    "compiler@eulerseq",
                    format!("expected 3 letters of xyzXYZ, found `{}`", a.value),
                ));
            }
            self.eulerseq = a.value.to_owned();
        }
        if let Some(a) = el.own("autolimits") {
            self.autolimits = a.value == "true";
        }
        if let Some(a) = el.own("assetdir") {
            self.meshdir = a.value.to_owned();
        }
        if let Some(a) = el.own("meshdir") {
            self.meshdir = a.value.to_owned();
        }
        if let Some(f) = self.flag(el, "main", "strippath", "compiler")? {
            self.strippath = f;
        }
        if let Some(f) = self.flag(el, "main", "fitaabb", "compiler")? {
            self.fitaabb = f;
        }
        if let Some(a) = el.own("inertiagrouprange") {
            let [lo, hi] = self.fixed::<2>(a, "compiler@inertiagrouprange")?;
            self.inertia_groups = [lo, hi];
        }
        if let Some(a) = el.own("settotalmass") {
            let m = self.fixed::<1>(a, "compiler@settotalmass")?[0];
            self.settotalmass = (m > 0.0).then_some((m, a));
        }
        self.boundmass = self.number(el, "main", "boundmass", "compiler", 0.0)?;
        self.boundinertia = self.number(el, "main", "boundinertia", "compiler", 0.0)?;
        for name in ["balanceinertia", "fusestatic"] {
            if self.flag(el, "main", name, "compiler")? == Some(true) && name == "balanceinertia" {
                self.warn(
                    el,
                    &format!("compiler@{name}"),
                    "ignored: inertias that violate A + B ≥ C are refused, not averaged",
                );
            }
        }
        if let Some(a) = el.own("inertiafromgeom") {
            self.inertia_from_geom = match a.value {
                "auto" => GeomInertia::Auto,
                "true" => GeomInertia::Always,
                "false" => GeomInertia::Never,
                other => {
                    return Err(self.err_attr(
                        a,
                        "compiler@inertiafromgeom",
                        format!("expected `auto`, `true` or `false`, found `{other}`"),
                    ))
                }
            };
        }
        Ok(())
    }

    /// Records the defaults of `el` (a `<default>`), inheriting those of `parent`.
    fn default_class(&mut self, el: El<'a>, parent: Option<&str>) -> Res<()> {
        let name = match (el.own("class"), parent) {
            (Some(a), _) => a.value.to_owned(),
            (None, None) => "main".to_owned(),
            (None, Some(_)) => {
                return Err(self.err_el(
                    el,
                    "default@class",
                    "expected a `class` name on a nested <default>, found none",
                ))
            }
        };
        let mut classes = parent.and_then(|p| self.defaults.get(p)).cloned().unwrap_or_default();
        let mut actuator = parent.and_then(|p| self.actuator_defaults.get(p)).cloned().unwrap_or_default();
        if parent.is_some() && self.defaults.contains_key(&name) {
            return Err(self.err_el(el, "default@class", format!("expected unique class names, found `{name}` twice")));
        }
        let kids = self.children(el);
        for child in kids.iter().filter(|c| c.tag() != "default") {
            let entry = classes.entry(child.tag().to_owned()).or_default();
            for a in child.node.attributes() {
                entry
                    .insert(a.name().to_owned(), Attr { value: a.value(), doc: child.doc, pos: a.range_value().start });
            }
        }
        for child in kids.iter().filter(|c| ACTUATOR_TAGS.contains(&c.tag())) {
            self.apply_actuator(*child, &mut actuator, &format!("default[{name}]/{}", child.tag()))?;
        }
        self.defaults.insert(name.clone(), classes);
        self.actuator_defaults.insert(name.clone(), actuator);
        for child in kids.iter().filter(|c| c.tag() == "default") {
            self.default_class(*child, Some(&name))?;
        }
        Ok(())
    }

    /// The bodies directly in `el` (worldbody or a frame in it), with their frame offset.
    #[allow(clippy::type_complexity)]
    fn collect_top(
        &self,
        el: El<'a>,
        frame: Isometry3<f64>,
        class: &str,
        bodies: &mut Vec<(El<'a>, Isometry3<f64>, String)>,
        sites: &mut Vec<(String, Isometry3<f64>, Option<SourceSpan>)>,
    ) -> Res<()> {
        for child in self.children(el) {
            match child.tag() {
                "body" => bodies.push((child, frame, class.to_owned())),
                "frame" => {
                    let c = self.class_of(child, class)?;
                    let f = frame * self.pose(child, &c, "worldbody/frame")?;
                    let cc = child.own("childclass").map_or(c, |a| a.value.to_owned());
                    self.collect_top(child, f, &cc, bodies, sites)?;
                }
                "site" => {
                    let c = self.class_of(child, class)?;
                    if let Some(n) = child.own("name") {
                        let p = self.pose(child, &c, &format!("worldbody/site[{}]", n.value))?;
                        sites.push((n.value.to_owned(), frame * p, self.spec_span(child)));
                    }
                }
                _ => {}
            }
        }
        Ok(())
    }

    fn body(&mut self, el: El<'a>, parent: Option<&str>, frame: Isometry3<f64>, inherited: &str) -> Res<()> {
        let name = match el.own("name") {
            Some(a) => a.value.to_owned(),
            None => {
                self.unnamed += 1;
                format!("body{}", self.unnamed)
            }
        };
        let path = format!("body[{name}]");
        let class = self.class_of(el, inherited)?;
        let childclass = match el.own("childclass") {
            Some(a) if !self.defaults.contains_key(a.value) => {
                return Err(self.err_attr(
                    a,
                    &format!("{path}@childclass"),
                    format!("expected a default class, found `{}`, which no <default> defines", a.value),
                ))
            }
            Some(a) => a.value.to_owned(),
            None => inherited.to_owned(),
        };
        let parent_from_body = frame * self.pose(el, &class, &path)?;
        let span = self.spec_span(el);

        // children, with <frame> offsets flattened
        let mut items: Vec<(El<'a>, Isometry3<f64>, String)> = Vec::new();
        self.flatten(el, Isometry3::identity(), &childclass, &mut items)?;

        // joints
        let mut joints: Vec<(JointSpec, El<'a>)> = Vec::new();
        for (j, _, jclass) in items.iter().filter(|(e, _, _)| e.tag() == "joint" || e.tag() == "freejoint") {
            let free = j.tag() == "freejoint" || self.get(*j, jclass, "type").is_some_and(|t| t.value == "free");
            if free && (parent.is_none() || parent == Some("world")) && self.spec.bodies.len() <= 1 {
                self.floating_root = true;
            }
            for attr in ["stiffness", "springref"] {
                if let Some(a) = self.get(*j, jclass, attr) {
                    if a.value.trim().parse::<f64>().is_ok_and(|v| v != 0.0) {
                        self.warn(
                            *j,
                            &format!("{path}/joint@{attr}"),
                            format!("ignored: joint {attr} `{}` (the spring is dropped)", a.value),
                        );
                    }
                }
            }
            if let Some(spec) =
                self.joint(*j, jclass, &name, parent.is_none() || parent == Some("world"), joints.len())?
            {
                joints.push((spec, *j));
            }
        }

        // inertial
        let inertial_el = items.iter().find(|(e, _, _)| e.tag() == "inertial").map(|(e, f, c)| (*e, *f, c.clone()));
        let use_geoms = match self.inertia_from_geom {
            GeomInertia::Always => true,
            GeomInertia::Never => false,
            GeomInertia::Auto => inertial_el.is_none(),
        };
        let inertial = if use_geoms {
            self.geom_inertial(&items, &path)?
        } else if let Some((ie, f, c)) = &inertial_el {
            self.inertial(*ie, *f, c, &path)?
        } else {
            Inertial::default()
        };
        let geoms = self.body_geoms(&items, &name, &path);
        self.geoms.extend(geoms);
        for attr in ["gravcomp", "mocap"] {
            if let Some(a) = self.get(el, &class, attr) {
                if !matches!(a.value.trim(), "0" | "false") {
                    self.warn(el, &format!("{path}@{attr}"), format!("ignored: body {attr} `{}`", a.value));
                }
            }
        }
        for (c, _, _) in items
            .iter()
            .filter(|(e, _, _)| matches!(e.tag(), "composite" | "flexcomp" | "replicate" | "attach" | "plugin"))
        {
            self.warn(*c, &format!("{path}/{}", c.tag()), "ignored: its bodies, joints and masses are not imported");
        }

        // the chain: intermediate massless bodies for every joint but the last
        let mut parent_name = parent.map(str::to_owned);
        let mut placement = parent_from_body;
        let n = joints.len();
        for (k, (joint, jel)) in joints.iter().enumerate() {
            if k + 1 == n {
                break;
            }
            let mid = format!("{name}/{}", joint.name);
            self.carriers.insert(mid.clone());
            let mut b = BodySpec::fixed(&mid, parent_name.as_deref(), placement);
            b.joint = joint.clone();
            b.source = span.clone();
            self.spec.bodies.push(b);
            self.origins.push(Origin { body: el, joint: Some(*jel), inertial: None });
            parent_name = Some(mid);
            placement = Isometry3::identity();
        }
        let mut body = BodySpec::fixed(&name, parent_name.as_deref(), placement);
        body.inertial = inertial;
        body.source = span;
        let mut joint_el = None;
        if let Some((joint, jel)) = joints.pop() {
            body.joint = joint;
            joint_el = Some(jel);
        }
        self.spec.bodies.push(body);
        self.origins.push(Origin { body: el, joint: joint_el, inertial: inertial_el.map(|(e, _, _)| e) });

        // sites, then child bodies
        for (s, f, sclass) in items.iter().filter(|(e, _, _)| e.tag() == "site") {
            if let Some(n) = s.own("name") {
                let p = self.pose(*s, sclass, &format!("{path}/site[{}]", n.value))?;
                self.spec.frames.push(FrameSpec {
                    name: n.value.to_owned(),
                    body: name.clone(),
                    body_from_frame: f * p,
                    source: self.spec_span(*s),
                });
            }
        }
        for (b, f, bclass) in items.iter().filter(|(e, _, _)| e.tag() == "body") {
            self.body(*b, Some(&name), *f, bclass)?;
        }
        Ok(())
    }

    /// The children of a body, `<frame>`s replaced by their contents (with their offset).
    fn flatten(
        &self,
        el: El<'a>,
        frame: Isometry3<f64>,
        class: &str,
        out: &mut Vec<(El<'a>, Isometry3<f64>, String)>,
    ) -> Res<()> {
        for child in self.children(el) {
            if child.tag() == "frame" {
                let c = self.class_of(child, class)?;
                let f = frame * self.pose(child, &c, "frame")?;
                let cc = child.own("childclass").map_or(c, |a| a.value.to_owned());
                self.flatten(child, f, &cc, out)?;
            } else if child.tag() == "body" {
                out.push((child, frame, class.to_owned()));
            } else {
                let c = self.class_of(child, class)?;
                out.push((child, frame, c));
            }
        }
        Ok(())
    }

    /// A `<joint>` or `<freejoint>`; `None` for a free joint (the body keeps its initial pose).
    fn joint(&self, el: El<'a>, class: &str, body: &str, top_level: bool, index: usize) -> Res<Option<JointSpec>> {
        let jname = el.own("name").map_or_else(|| format!("{body}_joint{index}"), |a| a.value.to_owned());
        let path = format!("body[{body}]/joint[{jname}]");
        let kind =
            if el.tag() == "freejoint" { "free" } else { self.get(el, class, "type").map_or("hinge", |a| a.value) };
        let kind = match kind {
            "hinge" => JointKind::Revolute,
            "slide" => JointKind::Prismatic,
            "free" => {
                if !top_level {
                    return Err(self.err_el(
                        el,
                        &path,
                        "expected a free joint only on a top-level body, found it on a nested body",
                    ));
                }
                return Ok(None);
            }
            "ball" => {
                return Err(self.unsupported(
                    el,
                    &format!("{path}@type"),
                    "expected `hinge`, `slide` or `free`, found `ball` (not supported)",
                ))
            }
            other => {
                return Err(self.err_el(
                    el,
                    &format!("{path}@type"),
                    format!("expected `hinge`, `slide`, `ball` or `free`, found `{other}`"),
                ))
            }
        };
        let axis = match self.get(el, class, "axis") {
            Some(a) => Vector3::from(self.fixed::<3>(a, &format!("{path}@axis"))?),
            None => Vector3::z(),
        };
        let mut joint = JointSpec::new(&jname, kind, axis);
        if let Some(a) = self.get(el, class, "pos") {
            joint.anchor = Vector3::from(self.fixed::<3>(a, &format!("{path}@pos"))?);
        }
        if let Some(a) = self.get(el, class, "ref") {
            if self.fixed::<1>(a, &format!("{path}@ref"))?[0] != 0.0 {
                return Err(DescriptionError {
                    kind: ErrorKind::Unsupported,
                    ..self.err_attr(
                        a,
                        &format!("{path}@ref"),
                        "expected ref = 0, found a non-zero reference position (not supported)",
                    )
                });
            }
        }
        let to_q = |x: f64| if kind == JointKind::Revolute { self.angle(x) } else { x };
        let range = match self.get(el, class, "range") {
            Some(a) => Some((self.fixed::<2>(a, &format!("{path}@range"))?, a)),
            None => None,
        };
        let limited = self.flag(el, class, "limited", &path)?.unwrap_or(self.autolimits && range.is_some());
        if limited {
            if let Some(([lo, hi], a)) = range {
                let (lo, hi) = (to_q(lo), to_q(hi));
                if lo > hi {
                    return Err(self.err_attr(
                        a,
                        &format!("{path}@range"),
                        format!("expected lower ≤ upper, found lower {lo} > upper {hi}"),
                    ));
                }
                joint.limits = Some([lo, hi]);
            }
        }
        joint.damping = self.number(el, class, "damping", &path, 0.0)?;
        joint.armature = self.number(el, class, "armature", &path, 0.0)?;
        joint.friction = self.number(el, class, "frictionloss", &path, 0.0)?;
        if let Some(a) = self.get(el, class, "actuatorfrcrange") {
            let [lo, hi] = self.fixed::<2>(a, &format!("{path}@actuatorfrcrange"))?;
            let on = self.flag(el, class, "actuatorfrclimited", &path)?.unwrap_or(self.autolimits);
            if on && lo.abs().max(hi.abs()) > 0.0 {
                joint.effort_limit = Some(lo.abs().max(hi.abs()));
            }
        }
        joint.source = self.spec_span(el);
        Ok(Some(joint))
    }

    fn inertial(&self, el: El<'a>, frame: Isometry3<f64>, class: &str, body_path: &str) -> Res<Inertial> {
        let path = format!("{body_path}/inertial");
        let pose = frame * self.pose(el, class, &path)?;
        let mass_attr = el
            .own("mass")
            .ok_or_else(|| self.err_el(el, &format!("{path}@mass"), "expected a `mass` attribute, found none"))?;
        let mass = self.fixed::<1>(mass_attr, &format!("{path}@mass"))?[0];
        let inertia = match (el.own("diaginertia"), el.own("fullinertia")) {
            (Some(_), Some(b)) => {
                return Err(self.err_attr(
                    b,
                    &format!("{path}@fullinertia"),
                    "expected one of `diaginertia` and `fullinertia`, found both",
                ))
            }
            (Some(a), None) => {
                Matrix3::from_diagonal(&Vector3::from(self.fixed::<3>(a, &format!("{path}@diaginertia"))?))
            }
            (None, Some(a)) => {
                let [xx, yy, zz, xy, xz, yz] = self.fixed::<6>(a, &format!("{path}@fullinertia"))?;
                Matrix3::new(xx, xy, xz, xy, yy, yz, xz, yz, zz)
            }
            (None, None) => {
                return Err(self.err_el(
                    el,
                    &format!("{path}@diaginertia"),
                    "expected `diaginertia` or `fullinertia`, found neither",
                ))
            }
        };
        let r = pose.rotation.to_rotation_matrix().into_inner();
        Ok(Inertial { mass, com: pose.translation.vector, inertia: r * inertia * r.transpose() })
    }

    /// The shape, placement (in the body frame) and mass properties at unit density of a geom.
    fn resolve_geom(&self, g: El<'a>, frame: &Isometry3<f64>, class: &str, path: &str) -> Res<ResolvedGeom> {
        let gtype = self.get(g, class, "type").map_or("sphere", |a| a.value);
        let shell = self.flag(g, class, "shellinertia", path)?.unwrap_or(false);
        let size: Vec<f64> = match self.get(g, class, "size") {
            Some(a) => self.numbers(a, &format!("{path}@size"))?,
            None => Vec::new(),
        };
        let mut size = [size.first().copied(), size.get(1).copied(), size.get(2).copied()];
        let need = |n: usize, size: &[Option<f64>; 3], gtype: &str| -> Res<()> {
            if size.iter().take(n).any(|s| s.is_none()) {
                Err(self.err_el(
                    g,
                    &format!("{path}@size"),
                    format!("expected at least {n} numbers for a {gtype}, found {}", size.iter().flatten().count()),
                ))
            } else {
                Ok(())
            }
        };
        let mesh_attr = self.get(g, class, "mesh");
        if gtype == "mesh" && mesh_attr.is_none() {
            return Err(self.err_el(
                g,
                &format!("{path}@mesh"),
                "expected a `mesh` attribute on a mesh geom, found none",
            ));
        }
        // pose: fromto (capsule, cylinder, box, ellipsoid) or pos + orientation
        let mut pose = match self.get(g, class, "fromto") {
            Some(a) if matches!(gtype, "capsule" | "cylinder" | "box" | "ellipsoid") && mesh_attr.is_none() => {
                let v = self.fixed::<6>(a, &format!("{path}@fromto"))?;
                let (p0, p1) = (Vector3::new(v[0], v[1], v[2]), Vector3::new(v[3], v[4], v[5]));
                let d = p1 - p0;
                let half = d.norm() / 2.0;
                if matches!(gtype, "box" | "ellipsoid") {
                    size = [size[0], size[0], Some(half)];
                } else {
                    size = [size[0], Some(half), None];
                }
                let rot = from_zaxis([d.x, d.y, d.z]).ok_or_else(|| {
                    self.err_attr(
                        a,
                        &format!("{path}@fromto"),
                        "expected two distinct points, found the same point twice",
                    )
                })?;
                Isometry3::from_parts(Translation3::from((p0 + p1) / 2.0), rot)
            }
            _ => self.pose(g, class, path)?,
        };
        if let Some(m) = mesh_attr {
            let asset = self.meshes.get(m.value).ok_or_else(|| {
                self.err_attr(
                    m,
                    &format!("{path}@mesh"),
                    format!("expected the name of a <mesh> asset, found `{}`", m.value),
                )
            })?;
            let props = self.mesh_properties(m.value, asset)?;
            let mesh_file = Some((asset.file.clone(), asset.transform));
            let offset = Isometry3::from_parts(
                Translation3::from(props.com),
                UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                    props.quat[0],
                    props.quat[1],
                    props.quat[2],
                    props.quat[3],
                )),
            );
            if gtype == "mesh" {
                if shell {
                    return Err(self.err_el(
                        g,
                        &format!("{path}@shellinertia"),
                        "expected the inertia of a mesh geom in its <mesh inertia=\"shell\">, found shellinertia on the geom",
                    ));
                }
                let placement = frame * pose;
                return Ok(ResolvedGeom {
                    placement,
                    shape: None,
                    volume: props.volume,
                    center: placement * offset,
                    mesh: Some(props),
                    mesh_file,
                });
            }
            // a primitive fitted to the mesh (MuJoCo's FitGeom), in the mesh's principal frame
            let fit_scale = self.number(g, class, "fitscale", path, 1.0)?;
            let b = props.box_half;
            let mut center = Vector3::zeros();
            let fitted: [f64; 3] = if !self.fitaabb {
                match gtype {
                    "sphere" => [(b.x + b.y + b.z) / 3.0, 0.0, 0.0],
                    "capsule" => {
                        let r = (b.x + b.y) / 2.0;
                        [r, (b.z - r / 2.0).max(0.0), 0.0]
                    }
                    "cylinder" => [(b.x + b.y) / 2.0, b.z, 0.0],
                    "ellipsoid" | "box" => [b.x, b.y, b.z],
                    other => {
                        return Err(self.err_el(
                            g,
                            &format!("{path}@type"),
                            format!(
                            "expected a sphere, capsule, cylinder, ellipsoid or box to fit to a mesh, found `{other}`"
                        ),
                        ))
                    }
                }
            } else {
                let (lo, hi) = props.aabb;
                center = (lo + hi) / 2.0;
                let h = hi - center;
                match gtype {
                    "sphere" => [h.x.max(h.y).max(h.z), 0.0, 0.0],
                    "capsule" => {
                        let r = h.x.max(h.y);
                        [r, h.z - r, 0.0]
                    }
                    "cylinder" => [h.x.max(h.y), h.z, 0.0],
                    "ellipsoid" | "box" => [h.x, h.y, h.z],
                    other => {
                        return Err(self.err_el(
                            g,
                            &format!("{path}@type"),
                            format!(
                            "expected a sphere, capsule, cylinder, ellipsoid or box to fit to a mesh, found `{other}`"
                        ),
                        ))
                    }
                }
            };
            size = fitted.map(|x| Some(x * fit_scale));
            pose = pose * offset * Translation3::from(center);
        }
        let placement = frame * pose;
        let pi = std::f64::consts::PI;
        let (volume, shape) = match gtype {
            "sphere" => {
                need(1, &size, gtype)?;
                let r = size[0].unwrap_or(0.0);
                (if shell { 4.0 * pi * r * r } else { 4.0 / 3.0 * pi * r.powi(3) }, Shape::Sphere { radius: r })
            }
            "capsule" | "cylinder" => {
                need(2, &size, gtype)?;
                let (r, hl) = (size[0].unwrap_or(0.0), size[1].unwrap_or(0.0));
                let h = 2.0 * hl;
                if gtype == "capsule" {
                    let v = if shell {
                        4.0 * pi * r * r + 2.0 * pi * r * h
                    } else {
                        pi * (r * r * h + 4.0 * r * r * r / 3.0)
                    };
                    (v, Shape::Capsule { radius: r, half_length: hl })
                } else {
                    let v = if shell { 2.0 * pi * r * r + 2.0 * pi * r * h } else { pi * r * r * h };
                    (v, Shape::Cylinder { radius: r, half_length: hl })
                }
            }
            "box" => {
                need(3, &size, gtype)?;
                let h = Vector3::new(size[0].unwrap_or(0.0), size[1].unwrap_or(0.0), size[2].unwrap_or(0.0));
                let v = if shell { 8.0 * (h.x * h.y + h.y * h.z + h.z * h.x) } else { 8.0 * h.x * h.y * h.z };
                (v, Shape::Box { half: h })
            }
            "ellipsoid" => {
                need(3, &size, gtype)?;
                let r = Vector3::new(size[0].unwrap_or(0.0), size[1].unwrap_or(0.0), size[2].unwrap_or(0.0));
                let v = if shell {
                    // Thomsen's approximation of the surface area, as MuJoCo
                    let p = 1.6075;
                    let t = (r.x * r.y).powf(p) + (r.y * r.z).powf(p) + (r.z * r.x).powf(p);
                    4.0 * pi * (t / 3.0).powf(1.0 / p)
                } else {
                    4.0 / 3.0 * pi * r.x * r.y * r.z
                };
                (v, Shape::Ellipsoid { radii: r })
            }
            other => {
                return Err(self.unsupported(
                    g,
                    &format!("{path}@type"),
                    format!("expected a sphere, box, ellipsoid, cylinder, capsule or mesh, found `{other}`"),
                ))
            }
        };
        Ok(ResolvedGeom {
            placement,
            shape: Some((shape, shell)),
            volume,
            center: placement,
            mesh: None,
            mesh_file: None,
        })
    }

    /// The mass properties of mesh asset `name`, computed once.
    fn mesh_properties(&self, name: &str, asset: &MeshAsset<'a>) -> Res<MeshProperties> {
        if let Some(done) = self.mesh_cache.borrow().get(name) {
            return done.clone().map_err(|m| self.err_el(asset.el, &format!("asset/mesh[{name}]"), m));
        }
        let result = (|| {
            let triangles = match (&asset.inline, &asset.file) {
                (Some(t), _) => t.clone(),
                (None, Some(f)) => crate::mesh::read(f)?,
                (None, None) => return Err("expected a `file` or `vertex` attribute, found neither".to_string()),
            };
            crate::mesh::properties(&triangles, &asset.transform, asset.inertia)
        })();
        self.mesh_cache.borrow_mut().insert(name.to_owned(), result.clone());
        result.map_err(|m| self.err_el(asset.el, &format!("asset/mesh[{name}]"), m))
    }

    /// Mass properties from the body's geoms (MuJoCo `inertiafromgeom`).
    fn geom_inertial(&self, items: &[(El<'a>, Isometry3<f64>, String)], body_path: &str) -> Res<Inertial> {
        // (mass, centre, rotation of the principal frame, principal moments)
        let mut parts: Vec<GeomMass> = Vec::new();
        for (g, frame, class) in items.iter().filter(|(e, _, _)| e.tag() == "geom") {
            let path = geom_path(*g, body_path);
            let group = self.number(*g, class, "group", &path, 0.0)?;
            if !(self.inertia_groups[0]..=self.inertia_groups[1]).contains(&group) {
                continue;
            }
            let explicit_mass = match self.get(*g, class, "mass") {
                Some(a) => Some(self.fixed::<1>(a, &format!("{path}@mass"))?[0]),
                None => None,
            };
            let density = self.number(*g, class, "density", &path, 1000.0)?;
            if explicit_mass == Some(0.0) || (explicit_mass.is_none() && density == 0.0) {
                continue;
            }
            let geom = self.resolve_geom(*g, frame, class, &path)?;
            let mass = explicit_mass.unwrap_or(density * geom.volume);
            if mass <= 1e-14 {
                continue;
            }
            let diag = match (&geom.mesh, &geom.shape) {
                (Some(props), _) => props.moments(mass),
                (None, Some((shape, shell))) => primitive_inertia(shape, *shell, mass).diagonal(),
                (None, None) => continue,
            };
            let r = geom.center.rotation.to_rotation_matrix().into_inner();
            parts.push((mass, geom.center.translation.vector, r, diag));
        }
        // one geom: its frame and moments, as MuJoCo copies them
        if let [(mass, com, r, diag)] = parts.as_slice() {
            return Ok(Inertial { mass: *mass, com: *com, inertia: r * Matrix3::from_diagonal(diag) * r.transpose() });
        }
        let mass: f64 = parts.iter().map(|p| p.0).sum();
        if mass <= 0.0 {
            return Ok(Inertial::default());
        }
        let com = parts.iter().map(|p| p.1 * p.0).sum::<Vector3<f64>>() / mass;
        let mut full = Matrix3::zeros();
        for (m, c, r, diag) in &parts {
            let d = c - com;
            full += r * Matrix3::from_diagonal(diag) * r.transpose()
                + (Matrix3::identity() * d.norm_squared() - d * d.transpose()) * *m;
        }
        // the principal moments and axes that MuJoCo compiles of the sum
        let (moments, quat) = crate::mesh::principal_axes(&full);
        let r = crate::mesh::quat_to_matrix(&quat);
        let inertia = r * Matrix3::from_diagonal(&moments) * r.transpose();
        Ok(Inertial { mass, com, inertia })
    }

    /// The geoms of a body as shapes for the export; what cannot be shown is skipped with a
    /// warning.
    fn body_geoms(&self, items: &[(El<'a>, Isometry3<f64>, String)], body: &str, body_path: &str) -> Vec<Geom> {
        let mut out = Vec::new();
        for (g, frame, class) in items.iter().filter(|(e, _, _)| e.tag() == "geom") {
            let path = geom_path(*g, body_path);
            let geom = match self.resolve_geom(*g, frame, class, &path) {
                Ok(geom) => geom,
                Err(e) => {
                    self.warn(*g, &path, format!("not exported: {}", e.message));
                    continue;
                }
            };
            let collision = ["contype", "conaffinity"]
                .iter()
                .any(|k| self.get(*g, class, k).is_none_or(|a| a.value.trim().parse::<f64>().is_ok_and(|v| v != 0.0)));
            let rgba = self.get(*g, class, "rgba").and_then(|a| self.fixed::<4>(a, "rgba").ok());
            let name = g.own("name").map_or(String::new(), |a| a.value.to_owned());
            let (shape, placement) = match (geom.shape, geom.mesh_file) {
                (Some((shape, _)), _) => (shape, geom.center),
                (None, Some((Some(file), t))) => {
                    // the mesh file's coordinates: p = S·R(refquat)ᵀ·(v − refpos)
                    let s = Vector3::from(t.scale);
                    let uniform = (s.x - s.y).abs() <= 1e-12 * s.x.abs() && (s.x - s.z).abs() <= 1e-12 * s.x.abs();
                    let q = t.refquat;
                    let identity = q == [1.0, 0.0, 0.0, 0.0];
                    if !identity && !uniform {
                        self.warn(*g, &path, "not exported: a mesh with both refquat and a non-uniform scale");
                        continue;
                    }
                    let r = crate::rotation::from_wxyz(q).unwrap_or_else(UnitQuaternion::identity).inverse();
                    let shift = -(r * Vector3::from(t.refpos)).component_mul(&s);
                    let inner = Isometry3::from_parts(Translation3::from(shift), r);
                    (Shape::Mesh { file, scale: t.scale }, geom.placement * inner)
                }
                (None, _) => {
                    self.warn(*g, &path, "not exported: a mesh given inline by its vertices");
                    continue;
                }
            };
            out.push(Geom { name, body: body.to_owned(), placement, shape, collision, rgba });
        }
        out
    }

    fn warn(&self, el: El, path: &str, message: impl Into<String>) {
        self.warnings.borrow_mut().push(Warning {
            file: self.sources[el.doc].name.clone(),
            span: self.span_of(el.doc, el.node.range().start),
            path: path.to_owned(),
            message: message.into(),
        });
    }

    /// Actuators on joints → servos; position-like ones (`<position>`, or `<general>` with a
    /// fixed gain and an affine bias `0, −kp, −kv`) give kp, kv (or kv from `dampratio`),
    /// the force range, the control range and the gear. Other actuators are listed as
    /// warnings: the controller cannot drive their joints.
    fn actuators(&mut self, top: &[El<'a>]) -> Res<BTreeMap<String, Servo>> {
        let mut servos = BTreeMap::new();
        let mut index = 0u32;
        let sections: Vec<El<'a>> = top.iter().copied().filter(|e| e.tag() == "actuator").collect();
        let mut dampratio: Vec<(String, f64, f64, El<'a>)> = Vec::new();
        for section in sections {
            for act in self.children(section) {
                index += 1;
                let tag = act.tag();
                let class = self.class_of(act, "main")?;
                let aname = act.own("name").map_or_else(|| format!("actuator{index}"), |a| a.value.to_owned());
                let path = format!("actuator/{tag}[{aname}]");
                let mut p = self.actuator_defaults.get(&class).cloned().unwrap_or_default();
                self.apply_actuator(act, &mut p, &path)?;
                let Some(joint) = act.own("joint") else {
                    self.warn(
                        act,
                        &path,
                        "ignored: only actuators on a joint are imported (this one drives a tendon, site or body)",
                    );
                    continue;
                };
                let Some(b) = self
                    .spec
                    .bodies
                    .iter()
                    .position(|b| b.joint.kind != JointKind::Fixed && b.joint.name == joint.value)
                else {
                    return Err(self.err_attr(
                        joint,
                        &format!("{path}@joint"),
                        format!("expected the name of a moving joint, found `{}`, which no joint has", joint.value),
                    ));
                };
                let position_like = p.gaintype == "fixed"
                    && p.biastype == "affine"
                    && p.gainprm[0] > 0.0
                    && p.biasprm[0] == 0.0
                    && (p.biasprm[1] + p.gainprm[0]).abs() <= 1e-12 * p.gainprm[0];
                if !position_like {
                    self.warn(
                        act,
                        &path,
                        format!(
                            "ignored: not a position servo (gain {} {:?}, bias {} {:?}); joint `{}` gets no servo",
                            p.gaintype,
                            &p.gainprm[..3],
                            p.biastype,
                            &p.biasprm[..3],
                            joint.value
                        ),
                    );
                    continue;
                }
                if p.dyntype != "none" {
                    self.warn(
                        act,
                        &path,
                        format!("actuator dynamics `{}` (timeconst) ignored: the servo acts at once", p.dyntype),
                    );
                }
                let kp = p.gainprm[0];
                let kv = if p.biasprm[2] <= 0.0 { -p.biasprm[2] } else { 0.0 };
                let mut servo = Servo { id: index, kp: Some(kp), kv: (kv > 0.0).then_some(kv), ..Default::default() };
                if p.biasprm[2] > 0.0 {
                    dampratio.push((joint.value.to_owned(), p.biasprm[2], p.gear, act));
                }
                if let Some([lo, hi]) = p.forcerange {
                    if p.forcelimited.unwrap_or(self.autolimits) && lo.abs().max(hi.abs()) > 0.0 {
                        servo.torque_limit = Some(lo.abs().max(hi.abs()));
                    }
                }
                let joint_spec = &mut self.spec.bodies[b].joint;
                if servo.torque_limit.is_none() {
                    servo.torque_limit = joint_spec.effort_limit;
                }
                if joint_spec.effort_limit.is_none() {
                    joint_spec.effort_limit = servo.torque_limit;
                }
                let limits = joint_spec.limits;
                if p.gear > 0.0 {
                    servo.gear_ratio = p.gear;
                }
                // the control range: ctrlrange when limited, else inheritrange × the joint range
                if p.inheritrange > 0.0 {
                    if let Some([lo, hi]) = limits {
                        let (mid, half) = ((lo + hi) / 2.0, (hi - lo) / 2.0 * p.inheritrange);
                        servo.ctrl_range = Some([mid - half, mid + half]);
                    }
                } else if let Some(range) = p.ctrlrange {
                    if p.ctrllimited.unwrap_or(self.autolimits) {
                        servo.ctrl_range = Some(range);
                    }
                }
                if servo.ctrl_range == limits {
                    servo.ctrl_range = None;
                }
                crate::yaml::check_servo(&servo)
                    .map_err(|(field, message)| self.err_el(act, &format!("{path}@{field}"), message))?;
                servos.insert(joint.value.to_owned(), servo);
            }
        }
        if !dampratio.is_empty() {
            let reflected = self.reflected_inertia();
            for (joint, ratio, gear, act) in dampratio {
                let servo = servos.get_mut(&joint).expect("a servo for every dampratio");
                match reflected.as_ref().and_then(|r| r.get(&joint)) {
                    Some(&inv_m) if inv_m > 0.0 => {
                        let m = 1.0 / (gear * gear * inv_m);
                        let kv = ratio * 2.0 * (servo.kp.unwrap_or(0.0) * m).sqrt();
                        servo.kv = (kv > 0.0).then_some(kv);
                    }
                    _ => {
                        self.warn(act, "dampratio", "ignored: the reflected inertia of its joint could not be computed")
                    }
                }
            }
        }
        Ok(servos)
    }

    /// Applies the attributes of an actuator element (or of one in a `<default>`) to `p`, with
    /// the meaning of its tag: MuJoCo keeps one actuator default per class, which every
    /// actuator kind reads and writes.
    fn apply_actuator(&self, el: El<'a>, p: &mut ActuatorParams, path: &str) -> Res<()> {
        let num = |name: &str| -> Res<Option<f64>> {
            el.own(name).map(|a| self.fixed::<1>(a, &format!("{path}@{name}")).map(|v| v[0])).transpose()
        };
        let pair = |name: &str| -> Res<Option<[f64; 2]>> {
            el.own(name).map(|a| self.fixed::<2>(a, &format!("{path}@{name}"))).transpose()
        };
        let flag = |name: &str| -> Res<Option<Option<bool>>> {
            match el.own(name) {
                None => Ok(None),
                Some(a) => match a.value {
                    "true" => Ok(Some(Some(true))),
                    "false" => Ok(Some(Some(false))),
                    "auto" => Ok(Some(None)),
                    other => Err(self.err_attr(
                        a,
                        &format!("{path}@{name}"),
                        format!("expected `true`, `false` or `auto`, found `{other}`"),
                    )),
                },
            }
        };
        if let Some(r) = pair("forcerange")? {
            p.forcerange = Some(r);
        }
        if let Some(r) = pair("ctrlrange")? {
            p.ctrlrange = Some(r);
        }
        if let Some(f) = flag("forcelimited")? {
            p.forcelimited = f;
        }
        if let Some(f) = flag("ctrllimited")? {
            p.ctrllimited = f;
        }
        if let Some(a) = el.own("gear") {
            if let Some(&g0) = self.numbers(a, &format!("{path}@gear"))?.first() {
                p.gear = g0;
            }
        }
        match el.tag() {
            "general" => {
                for (name, target) in [("gainprm", &mut p.gainprm), ("biasprm", &mut p.biasprm)] {
                    if let Some(a) = el.own(name) {
                        let v = self.numbers(a, &format!("{path}@{name}"))?;
                        *target = [0.0; 3];
                        for (t, x) in target.iter_mut().zip(&v) {
                            *t = *x;
                        }
                    }
                }
                for (name, target) in
                    [("gaintype", &mut p.gaintype), ("biastype", &mut p.biastype), ("dyntype", &mut p.dyntype)]
                {
                    if let Some(a) = el.own(name) {
                        *target = a.value.to_owned();
                    }
                }
            }
            "position" => {
                let kp = num("kp")?.unwrap_or(p.gainprm[0]);
                let (kv, ratio) = (num("kv")?, num("dampratio")?);
                if kv.is_some() && ratio.is_some() {
                    return Err(self.err_el(
                        el,
                        &format!("{path}@kv"),
                        "expected one of `kv` and `dampratio`, found both",
                    ));
                }
                p.gainprm[0] = kp;
                p.biasprm[0] = 0.0;
                p.biasprm[1] = -kp;
                if let Some(kv) = kv {
                    p.biasprm[2] = -kv;
                }
                if let Some(r) = ratio {
                    p.biasprm[2] = r;
                }
                if let Some(t) = num("timeconst")? {
                    p.dyntype = if t == 0.0 { "none".into() } else { "filterexact".into() };
                }
                if let Some(r) = num("inheritrange")? {
                    p.inheritrange = r;
                }
                p.gaintype = "fixed".into();
                p.biastype = "affine".into();
            }
            "motor" => {
                p.gainprm = [1.0, 0.0, 0.0];
                p.biasprm = [0.0; 3];
                p.gaintype = "fixed".into();
                p.biastype = "none".into();
            }
            "velocity" => {
                let kv = num("kv")?.unwrap_or(1.0);
                p.gainprm = [kv, 0.0, 0.0];
                p.biasprm = [0.0, 0.0, -kv];
                p.gaintype = "fixed".into();
                p.biastype = "affine".into();
            }
            other => {
                // intvelocity, damper, cylinder, muscle, adhesion, pid, dcmotor, orientation…
                p.gaintype = other.to_owned();
            }
        }
        Ok(())
    }

    /// `(M⁻¹)_jj` at q = 0 for every moving joint, by name: the joint-space inertia of the
    /// tree (with a free base where the MJCF root had a free joint), armature included.
    fn reflected_inertia(&self) -> Option<HashMap<String, f64>> {
        let model = self.spec.compile().ok()?;
        let mut data = Data::new(&model);
        forward_kinematics(&model, &mut data, &model.zero_configuration());
        let root = if self.floating_root { 6 } else { 0 };
        let n = root + model.nq;
        let mut m = DMatrix::<f64>::zeros(n, n);
        let mut jac = Matrix6xX::zeros(model.nq);
        for b in 0..model.nbody {
            let mass = model.body_mass[b];
            if mass == 0.0 && model.body_inertia[b].amax() == 0.0 {
                continue;
            }
            let c = data.point_in_world(b, &model.body_com[b]);
            point_jacobian(&model, &data, b, &c, &mut jac);
            let mut j = DMatrix::<f64>::zeros(6, n);
            if root == 6 {
                let r = c - data.body_position[0];
                for k in 0..3 {
                    j[(k, k)] = 1.0;
                    j[(3 + k, 3 + k)] = 1.0;
                }
                // linear velocity of the point from a base rotation ω: ω × r
                let skew = nalgebra::Matrix3::new(0.0, r.z, -r.y, -r.z, 0.0, r.x, r.y, -r.x, 0.0);
                j.view_mut((0, 3), (3, 3)).copy_from(&skew);
            }
            j.view_mut((0, root), (6, model.nq)).copy_from(&jac);
            let rot = data.body_rotation[b];
            let inertia = rot * model.body_inertia[b] * rot.transpose();
            let jv = j.rows(0, 3);
            let jw = j.rows(3, 3);
            m += jv.transpose() * jv * mass + jw.transpose() * inertia * jw;
        }
        for q in 0..model.nq {
            m[(root + q, root + q)] += model.joint_armature[q];
        }
        let inv = m.cholesky()?.inverse();
        Some((0..model.nq).map(|q| (model.joint_name[q].clone(), inv[(root + q, root + q)])).collect())
    }

    /// Compiles the spec once so that its errors name the MJCF element.
    fn check(&self) -> Res<()> {
        let Err(e) = self.spec.compile() else { return Ok(()) };
        let index =
            e.path.strip_prefix("bodies[").and_then(|t| t.split_once(']')).and_then(|(i, _)| i.parse::<usize>().ok());
        let Some(i) = index else {
            return Err(DescriptionError::invalid(&self.sources[0].name, e.span, e.path, e.message));
        };
        let rest = e.path.split_once("].").map_or("", |(_, r)| r).to_owned();
        let origin = &self.origins[i];
        let name = &self.spec.bodies[i].name;
        let (el, path) = if let Some(field) = rest.strip_prefix("inertial.") {
            let attr = match field {
                "inertia" => "diaginertia|fullinertia",
                "com" => "pos",
                other => other,
            };
            (origin.inertial.unwrap_or(origin.body), format!("body[{name}]/inertial@{attr}"))
        } else if let Some(field) = rest.strip_prefix("joint.") {
            let attr = match field {
                "limits" => "range",
                "friction" => "frictionloss",
                "anchor" => "pos",
                other => other,
            };
            (
                origin.joint.unwrap_or(origin.body),
                format!("body[{name}]/joint[{}]@{attr}", self.spec.bodies[i].joint.name),
            )
        } else {
            (origin.body, format!("body[{name}]@{}", if rest == "origin" { "pos" } else { &rest }))
        };
        Err(self.err_el(el, &path, e.message))
    }
}
