//! MJCF import: the kinematic and inertial subset of a MuJoCo model.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use aplomb_model::{BodySpec, FrameSpec, Inertial, JointKind, JointSpec, ModelSpec, SourceSpan};
use nalgebra::{Isometry3, Matrix3, Translation3, UnitQuaternion, Vector3};
use roxmltree::{Document, Node};

use crate::error::{DescriptionError, ErrorKind};
use crate::robot::{Robot, Servo};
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
    Document::parse(text).map_err(|e| {
        let p = e.pos();
        DescriptionError::new(
            ErrorKind::Syntax,
            name,
            Some(SourceSpan { line: p.row as usize, column: p.col as usize }),
            "",
            format!("malformed XML: {e}"),
        )
    })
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
        spec: ModelSpec { source_file: Some(file.to_owned()), ..Default::default() },
        origins: Vec::new(),
        unnamed: 0,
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
    spec: ModelSpec,
    origins: Vec<Origin<'a>>,
    unnamed: usize,
}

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
        for el in top.iter().filter(|e| e.tag() == "default") {
            self.default_class(*el, None)?;
        }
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
        let servos = self.actuators(&top)?;
        self.check()?;
        Ok(Robot { spec: std::mem::take(&mut self.spec), servos, ..Default::default() })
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
        self.defaults.insert(name.clone(), classes);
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

        // the chain: intermediate massless bodies for every joint but the last
        let mut parent_name = parent.map(str::to_owned);
        let mut placement = parent_from_body;
        let n = joints.len();
        for (k, (joint, jel)) in joints.iter().enumerate() {
            if k + 1 == n {
                break;
            }
            let mid = format!("{name}/{}", joint.name);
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

    /// Mass properties from the body's geoms (MuJoCo `inertiafromgeom`).
    fn geom_inertial(&self, items: &[(El<'a>, Isometry3<f64>, String)], body_path: &str) -> Res<Inertial> {
        let mut parts: Vec<(f64, Vector3<f64>, Matrix3<f64>)> = Vec::new();
        for (g, frame, class) in items.iter().filter(|(e, _, _)| e.tag() == "geom") {
            let gname = g.own("name").map_or("".to_owned(), |a| a.value.to_owned());
            let path = format!("{body_path}/geom[{gname}]");
            let group = self.number(*g, class, "group", &path, 0.0)?;
            if !(0.0..=5.0).contains(&group) {
                continue;
            }
            let gtype = self.get(*g, class, "type").map_or("sphere", |a| a.value);
            let explicit_mass = match self.get(*g, class, "mass") {
                Some(a) => Some(self.fixed::<1>(a, &format!("{path}@mass"))?[0]),
                None => None,
            };
            let density = self.number(*g, class, "density", &path, 1000.0)?;
            if explicit_mass == Some(0.0) || (explicit_mass.is_none() && density == 0.0) {
                continue;
            }
            let size: Vec<f64> = match self.get(*g, class, "size") {
                Some(a) => self.numbers(a, &format!("{path}@size"))?,
                None => Vec::new(),
            };
            let need = |n: usize| -> Res<()> {
                if size.len() < n {
                    Err(self.err_el(
                        *g,
                        &format!("{path}@size"),
                        format!("expected at least {n} numbers for a {gtype}, found {}", size.len()),
                    ))
                } else {
                    Ok(())
                }
            };
            // pose: fromto (capsule, cylinder, box, ellipsoid) or pos + orientation
            let mut half_length = None;
            let pose = match self.get(*g, class, "fromto") {
                Some(a) if matches!(gtype, "capsule" | "cylinder" | "box" | "ellipsoid") => {
                    let v = self.fixed::<6>(a, &format!("{path}@fromto"))?;
                    let (p0, p1) = (Vector3::new(v[0], v[1], v[2]), Vector3::new(v[3], v[4], v[5]));
                    let d = p1 - p0;
                    half_length = Some(d.norm() / 2.0);
                    let rot = from_zaxis([d.x, d.y, d.z]).ok_or_else(|| {
                        self.err_attr(
                            a,
                            &format!("{path}@fromto"),
                            "expected two distinct points, found the same point twice",
                        )
                    })?;
                    Isometry3::from_parts(Translation3::from((p0 + p1) / 2.0), rot)
                }
                _ => self.pose(*g, class, &path)?,
            };
            // volume and inertia at unit density, about the geom centre in geom axes
            let (volume, diag) = match gtype {
                "sphere" => {
                    need(1)?;
                    let r = size[0];
                    let v = 4.0 / 3.0 * std::f64::consts::PI * r.powi(3);
                    (v, Vector3::repeat(0.4 * v * r * r))
                }
                "box" => {
                    need(if half_length.is_some() { 2 } else { 3 })?;
                    let (a, b, c) = (size[0], size[1], half_length.unwrap_or_else(|| size[2]));
                    let v = 8.0 * a * b * c;
                    (v, Vector3::new(v / 3.0 * (b * b + c * c), v / 3.0 * (a * a + c * c), v / 3.0 * (a * a + b * b)))
                }
                "ellipsoid" => {
                    need(3)?;
                    let (a, b, c) = (size[0], size[1], size[2]);
                    let v = 4.0 / 3.0 * std::f64::consts::PI * a * b * c;
                    (v, Vector3::new(v / 5.0 * (b * b + c * c), v / 5.0 * (a * a + c * c), v / 5.0 * (a * a + b * b)))
                }
                "cylinder" => {
                    need(if half_length.is_some() { 1 } else { 2 })?;
                    let (r, h) = (size[0], half_length.unwrap_or_else(|| size[1]) * 2.0);
                    let v = std::f64::consts::PI * r * r * h;
                    let perp = v * (3.0 * r * r + h * h) / 12.0;
                    (v, Vector3::new(perp, perp, v * r * r / 2.0))
                }
                "capsule" => {
                    need(if half_length.is_some() { 1 } else { 2 })?;
                    let (r, h) = (size[0], half_length.unwrap_or_else(|| size[1]) * 2.0);
                    let vs = 4.0 / 3.0 * std::f64::consts::PI * r.powi(3);
                    let vc = std::f64::consts::PI * r * r * h;
                    let perp = vc * (3.0 * r * r + h * h) / 12.0 + vs * (0.4 * r * r + h * h / 4.0 + 3.0 * r * h / 8.0);
                    (vs + vc, Vector3::new(perp, perp, vc * r * r / 2.0 + vs * 0.4 * r * r))
                }
                other => {
                    return Err(self.unsupported(
                        *g,
                        &format!("{path}@type"),
                        format!("expected a sphere, box, ellipsoid, cylinder or capsule to compute inertia from, found `{other}`; give the body an <inertial> or the geom mass=\"0\""),
                    ))
                }
            };
            let mass = explicit_mass.unwrap_or(density * volume);
            let scale = if volume > 0.0 { mass / volume } else { 0.0 };
            let pose = frame * pose;
            let r = pose.rotation.to_rotation_matrix().into_inner();
            parts.push((mass, pose.translation.vector, r * Matrix3::from_diagonal(&(diag * scale)) * r.transpose()));
        }
        let mass: f64 = parts.iter().map(|p| p.0).sum();
        if mass <= 0.0 {
            return Ok(Inertial::default());
        }
        let com = parts.iter().map(|p| p.1 * p.0).sum::<Vector3<f64>>() / mass;
        let mut inertia = Matrix3::zeros();
        for (m, c, i) in &parts {
            let d = c - com;
            inertia += i + (Matrix3::identity() * d.norm_squared() - d * d.transpose()) * *m;
        }
        Ok(Inertial { mass, com, inertia })
    }

    /// `<position>` actuators on joints → servos.
    fn actuators(&mut self, top: &[El<'a>]) -> Res<BTreeMap<String, Servo>> {
        let mut servos = BTreeMap::new();
        let mut index = 0u32;
        for section in top.iter().filter(|e| e.tag() == "actuator") {
            for act in self.children(*section) {
                index += 1;
                if act.tag() != "position" {
                    continue;
                }
                let class = self.class_of(act, "main")?;
                let aname = act.own("name").map_or_else(|| format!("actuator{index}"), |a| a.value.to_owned());
                let path = format!("actuator/position[{aname}]");
                let Some(joint) = act.own("joint") else { continue };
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
                let kp = self.number(act, &class, "kp", &path, 1.0)?;
                let kv = self.number(act, &class, "kv", &path, 0.0)?;
                let mut servo = Servo { id: index, kp: Some(kp), kv: (kv > 0.0).then_some(kv), ..Default::default() };
                if let Some(a) = self.get(act, &class, "forcerange") {
                    let [lo, hi] = self.fixed::<2>(a, &format!("{path}@forcerange"))?;
                    let on = self.flag(act, &class, "forcelimited", &path)?.unwrap_or(self.autolimits);
                    if on && lo.abs().max(hi.abs()) > 0.0 {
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
                if let Some(a) = self.get(act, &class, "gear") {
                    let g = self.numbers(a, &format!("{path}@gear"))?;
                    if let Some(&g0) = g.first() {
                        if g0 > 0.0 {
                            servo.gear_ratio = g0;
                        }
                    }
                }
                crate::yaml::check_servo(&servo)
                    .map_err(|(field, message)| self.err_el(act, &format!("{path}@{field}"), message))?;
                servos.insert(joint.value.to_owned(), servo);
            }
        }
        Ok(servos)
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
            let attr = if field == "inertia" { "diaginertia|fullinertia" } else { field };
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
