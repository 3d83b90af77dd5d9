//! URDF import: links, joints and inertials (urdf-rs for the model, roxmltree for positions).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use aplomb_model::{BodySpec, Inertial, JointKind, JointSpec, ModelSpec, SourceSpan};
use nalgebra::{Isometry3, Matrix3, Translation3, Vector3};
use roxmltree::{Document, Node};

use crate::error::{DescriptionError, ErrorKind};
use crate::robot::{Geom, Robot, Shape, Warning};
use crate::rotation::from_rpy;

/// The numeric attributes checked before urdf-rs reads the file: (element, attribute, count).
const NUMERIC: &[(&str, &str, usize)] = &[
    ("origin", "xyz", 3),
    ("origin", "rpy", 3),
    ("axis", "xyz", 3),
    ("limit", "lower", 1),
    ("limit", "upper", 1),
    ("limit", "effort", 1),
    ("limit", "velocity", 1),
    ("mass", "value", 1),
    ("inertia", "ixx", 1),
    ("inertia", "ixy", 1),
    ("inertia", "ixz", 1),
    ("inertia", "iyy", 1),
    ("inertia", "iyz", 1),
    ("inertia", "izz", 1),
    ("dynamics", "damping", 1),
    ("dynamics", "friction", 1),
];

fn span(doc: &Document, pos: usize) -> Option<SourceSpan> {
    let p = doc.text_pos_at(pos);
    Some(SourceSpan { line: p.row as usize, column: p.col as usize })
}

/// `link[base]/inertial/mass` for an element below a link or joint.
fn path_of(node: Node) -> String {
    let mut parts = Vec::new();
    for n in node.ancestors().filter(|n| n.is_element()) {
        let tag = n.tag_name().name();
        if tag == "robot" {
            break;
        }
        match n.attribute("name") {
            Some(name) if tag == "link" || tag == "joint" => parts.push(format!("{tag}[{name}]")),
            _ => parts.push(tag.to_owned()),
        }
    }
    parts.reverse();
    parts.join("/")
}

pub(crate) fn load(text: &str, file: &str) -> Result<Robot, DescriptionError> {
    let doc = Document::parse(text).map_err(|e| {
        let p = e.pos();
        DescriptionError::new(
            ErrorKind::Syntax,
            file,
            Some(SourceSpan { line: p.row as usize, column: p.col as usize }),
            "",
            format!("malformed XML: {e}"),
        )
    })?;
    crate::check_depth(&doc, file)?;
    let root = doc.root_element();
    if !root.has_tag_name("robot") {
        return Err(DescriptionError::invalid(
            file,
            span(&doc, root.range().start),
            "",
            format!("expected a <robot> root element, found <{}>", root.tag_name().name()),
        ));
    }

    // numbers, with their positions
    for node in root.descendants().filter(|n| n.is_element()) {
        for &(tag, attr, count) in NUMERIC.iter().filter(|(t, _, _)| node.has_tag_name(*t)) {
            let Some(a) = node.attribute_node(attr) else { continue };
            let path = format!("{}@{attr}", path_of(node));
            let at = span(&doc, a.range_value().start);
            let words: Vec<&str> = a.value().split_whitespace().collect();
            for w in &words {
                match w.parse::<f64>() {
                    Err(_) => {
                        return Err(DescriptionError::invalid(
                            file,
                            at,
                            path,
                            format!("expected a number, found `{w}`"),
                        ))
                    }
                    Ok(x) if !x.is_finite() => {
                        return Err(DescriptionError::invalid(
                            file,
                            at,
                            path,
                            format!("expected a finite number, found `{w}`"),
                        ))
                    }
                    Ok(_) => {}
                }
            }
            if words.len() != count {
                return Err(DescriptionError::invalid(
                    file,
                    at,
                    path,
                    format!("expected {count} numbers in <{tag} {attr}>, found {}", words.len()),
                ));
            }
        }
    }

    // names and references
    let mut links: HashMap<&str, Node> = HashMap::new();
    for link in root.children().filter(|n| n.has_tag_name("link")) {
        let name = link.attribute("name").unwrap_or("");
        if name.is_empty() {
            return Err(DescriptionError::invalid(
                file,
                span(&doc, link.range().start),
                "link@name",
                "expected a link name, found none",
            ));
        }
        if links.insert(name, link).is_some() {
            return Err(DescriptionError::invalid(
                file,
                span(&doc, link.range().start),
                format!("link[{name}]@name"),
                format!("expected unique link names, found `{name}` twice"),
            ));
        }
    }
    let mut joint_of_child: HashMap<&str, Node> = HashMap::new();
    let mut joint_nodes: HashMap<&str, Node> = HashMap::new();
    for joint in root.children().filter(|n| n.has_tag_name("joint")) {
        let name = joint.attribute("name").unwrap_or("");
        let jpath = format!("joint[{name}]");
        let at = span(&doc, joint.range().start);
        if joint_nodes.insert(name, joint).is_some() {
            return Err(DescriptionError::invalid(
                file,
                at,
                format!("{jpath}@name"),
                format!("expected unique joint names, found `{name}` twice"),
            ));
        }
        for role in ["parent", "child"] {
            let Some(el) = joint.children().find(|n| n.has_tag_name(role)) else {
                return Err(DescriptionError::invalid(
                    file,
                    at,
                    format!("{jpath}/{role}"),
                    format!("expected a <{role} link=...> element, found none"),
                ));
            };
            let link = el.attribute("link").unwrap_or("");
            if !links.contains_key(link) {
                return Err(DescriptionError::invalid(
                    file,
                    span(&doc, el.range().start),
                    format!("{jpath}/{role}@link"),
                    format!("expected the name of a link, found `{link}`, which no link has"),
                ));
            }
            if role == "child" {
                if let Some(other) = joint_of_child.insert(link, joint) {
                    return Err(DescriptionError::invalid(
                        file,
                        span(&doc, el.range().start),
                        format!("{jpath}/child@link"),
                        format!("expected each link to be the child of one joint, found `{link}` also the child of joint `{}`", other.attribute("name").unwrap_or("")),
                    ));
                }
            }
        }
        let kind = joint.attribute("type").unwrap_or("");
        if !matches!(kind, "revolute" | "continuous" | "prismatic" | "fixed") {
            let (k, msg) = match kind {
                "floating" | "planar" | "spherical" => (
                    ErrorKind::Unsupported,
                    format!(
                        "expected `revolute`, `continuous`, `prismatic` or `fixed`, found `{kind}` (not supported)"
                    ),
                ),
                _ => (
                    ErrorKind::Invalid,
                    format!("expected `revolute`, `continuous`, `prismatic` or `fixed`, found `{kind}`"),
                ),
            };
            return Err(DescriptionError::new(k, file, at, format!("{jpath}@type"), msg));
        }
    }

    // the model itself; urdf-rs reads the text without what it need not understand
    // (visuals, collisions, materials: read here, with warnings instead of errors)
    let mut warnings = Vec::new();
    let mut geoms = Vec::new();
    let base = Path::new(file).parent().unwrap_or(Path::new("."));
    let materials = top_materials(root);
    for link in root.children().filter(|n| n.has_tag_name("link")) {
        let name = link.attribute("name").unwrap_or("");
        let mut has_geometry = false;
        for g in link.children().filter(|n| n.has_tag_name("visual") || n.has_tag_name("collision")) {
            has_geometry = true;
            match geometry(g, name, base, &materials) {
                Ok(geom) => geoms.push(geom),
                Err(message) => warnings.push(Warning {
                    file: file.to_owned(),
                    span: span(&doc, g.range().start),
                    path: path_of(g),
                    message: format!("not exported: {message}"),
                }),
            }
            for t in g.descendants().filter(|n| n.has_tag_name("texture") && n.attribute("filename").is_none()) {
                warnings.push(Warning {
                    file: file.to_owned(),
                    span: span(&doc, t.range().start),
                    path: path_of(t),
                    message: "a <texture> without filename: ignored".into(),
                });
            }
        }
        if has_geometry && !link.children().any(|n| n.has_tag_name("inertial")) {
            warnings.push(Warning {
                file: file.to_owned(),
                span: span(&doc, link.range().start),
                path: format!("link[{name}]"),
                message: "no <inertial>: the link is massless (for URDF, mass is never computed from its geometry)"
                    .into(),
            });
        }
    }
    let mut stripped = text.to_owned();
    let ignored = |n: &Node| {
        let tag = n.tag_name().name();
        let under_link = n.parent_element().is_some_and(|p| p.has_tag_name("link"));
        let top = n.parent_element().is_some_and(|p| p == root);
        (under_link && matches!(tag, "visual" | "collision"))
            || (top && matches!(tag, "material" | "gazebo" | "transmission"))
    };
    for n in root.descendants().filter(|n| n.is_element() && ignored(n)) {
        let r = n.range();
        let blank: String = text[r.clone()].chars().map(|c| if c == '\n' { '\n' } else { ' ' }).collect();
        stripped.replace_range(r, &blank);
    }
    let urdf = urdf_rs::read_from_string(&stripped)
        .map_err(|e| DescriptionError::invalid(file, None, "", format!("URDF not understood: {e}")))?;
    let mut spec = ModelSpec { name: urdf.name.clone(), source_file: Some(file.to_owned()), ..Default::default() };
    let joints: HashMap<&str, &urdf_rs::Joint> = urdf.joints.iter().map(|j| (j.child.link.as_str(), j)).collect();
    for link in &urdf.links {
        let lnode = links[link.name.as_str()];
        let mut body = BodySpec::fixed(&link.name, None, Isometry3::identity());
        body.source = span(&doc, lnode.range().start);
        let i = &link.inertial;
        let r = from_rpy(i.origin.rpy.0).to_rotation_matrix().into_inner();
        let principal = Matrix3::new(
            i.inertia.ixx,
            i.inertia.ixy,
            i.inertia.ixz, //
            i.inertia.ixy,
            i.inertia.iyy,
            i.inertia.iyz, //
            i.inertia.ixz,
            i.inertia.iyz,
            i.inertia.izz,
        );
        body.inertial =
            Inertial { mass: i.mass.value, com: Vector3::from(i.origin.xyz.0), inertia: r * principal * r.transpose() };
        if let Some(j) = joints.get(link.name.as_str()) {
            let jnode = joint_nodes[j.name.as_str()];
            body.parent = Some(j.parent.link.clone());
            body.parent_from_body =
                Isometry3::from_parts(Translation3::from(Vector3::from(j.origin.xyz.0)), from_rpy(j.origin.rpy.0));
            let kind = match j.joint_type {
                urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => JointKind::Revolute,
                urdf_rs::JointType::Prismatic => JointKind::Prismatic,
                _ => JointKind::Fixed,
            };
            let mut joint = JointSpec::new(&j.name, kind, Vector3::from(j.axis.xyz.0));
            let has_limit = jnode.children().any(|n| n.has_tag_name("limit"));
            let l = &j.limit;
            if has_limit && j.joint_type != urdf_rs::JointType::Continuous && l.lower.is_finite() && l.upper.is_finite()
            {
                joint.limits = Some([l.lower, l.upper]);
            }
            if has_limit && l.effort.is_finite() && l.effort > 0.0 {
                joint.effort_limit = Some(l.effort);
            }
            if has_limit && l.velocity.is_finite() && l.velocity > 0.0 {
                joint.velocity_limit = Some(l.velocity);
            }
            if let Some(d) = &j.dynamics {
                joint.damping = d.damping;
                joint.friction = d.friction;
            }
            joint.source = span(&doc, jnode.range().start);
            body.joint = joint;
        }
        spec.bodies.push(body);
    }

    // check once, naming the URDF element
    if let Err(e) = spec.compile() {
        let index =
            e.path.strip_prefix("bodies[").and_then(|t| t.split_once(']')).and_then(|(i, _)| i.parse::<usize>().ok());
        let Some(i) = index else {
            return Err(DescriptionError::invalid(file, e.span, "robot", e.message));
        };
        let body = &spec.bodies[i];
        let rest = e.path.split_once("].").map_or("", |(_, r)| r);
        let jnode = joints.get(body.name.as_str()).map(|j| joint_nodes[j.name.as_str()]);
        let lnode = links[body.name.as_str()];
        let find = |n: Node<'_, '_>, tag: &str| n.descendants().find(|c| c.has_tag_name(tag)).map(|c| c.range().start);
        let (path, pos) = match rest {
            "inertial.mass" => (format!("link[{}]/inertial/mass@value", body.name), find(lnode, "mass")),
            "inertial.inertia" => (format!("link[{}]/inertial/inertia", body.name), find(lnode, "inertia")),
            "inertial.com" => (format!("link[{}]/inertial/origin@xyz", body.name), find(lnode, "origin")),
            "joint.limits" => (format!("joint[{}]/limit", body.joint.name), jnode.and_then(|n| find(n, "limit"))),
            "joint.axis" => (format!("joint[{}]/axis@xyz", body.joint.name), jnode.and_then(|n| find(n, "axis"))),
            "parent" => (format!("link[{}]", body.name), Some(lnode.range().start)),
            other => (format!("link[{}].{other}", body.name), jnode.map(|n| n.range().start)),
        };
        let at = pos.and_then(|p| span(&doc, p)).or(e.span);
        return Err(DescriptionError::invalid(file, at, path, e.message));
    }
    Ok(Robot { spec, geoms, warnings, ..Default::default() })
}

/// `rgba` of the top-level `<material name>` elements.
fn top_materials<'a>(root: Node<'a, 'a>) -> HashMap<&'a str, [f64; 4]> {
    root.children()
        .filter(|n| n.has_tag_name("material"))
        .filter_map(|m| Some((m.attribute("name")?, color(m)?)))
        .collect()
}

fn color(material: Node) -> Option<[f64; 4]> {
    let c = material.children().find(|n| n.has_tag_name("color"))?.attribute("rgba")?;
    let v: Vec<f64> = c.split_whitespace().map(|t| t.parse().ok()).collect::<Option<_>>()?;
    <[f64; 4]>::try_from(v).ok().filter(|v| v.iter().all(|x| x.is_finite()))
}

fn numbers(node: Node, attr: &str, count: usize) -> Result<Vec<f64>, String> {
    let text = node.attribute(attr).ok_or_else(|| format!("<{}> without `{attr}`", node.tag_name().name()))?;
    let v: Vec<f64> = text
        .split_whitespace()
        .map(|t| t.parse::<f64>().ok().filter(|x| x.is_finite()))
        .collect::<Option<_>>()
        .ok_or_else(|| format!("<{} {attr}=\"{text}\">: expected numbers", node.tag_name().name()))?;
    if v.len() != count {
        return Err(format!("<{} {attr}>: expected {count} numbers, found {}", node.tag_name().name(), v.len()));
    }
    Ok(v)
}

/// A `<visual>` or `<collision>` of link `link` as a geom.
fn geometry(g: Node, link: &str, base: &Path, materials: &HashMap<&str, [f64; 4]>) -> Result<Geom, String> {
    let mut placement = Isometry3::identity();
    if let Some(o) = g.children().find(|n| n.has_tag_name("origin")) {
        let xyz = if o.attribute("xyz").is_some() { numbers(o, "xyz", 3)? } else { vec![0.0; 3] };
        let rpy = if o.attribute("rpy").is_some() { numbers(o, "rpy", 3)? } else { vec![0.0; 3] };
        placement =
            Isometry3::from_parts(Translation3::new(xyz[0], xyz[1], xyz[2]), from_rpy([rpy[0], rpy[1], rpy[2]]));
    }
    let geometry = g.children().find(|n| n.has_tag_name("geometry")).ok_or("no <geometry>")?;
    let shape = geometry.children().find(|n| n.is_element()).ok_or("an empty <geometry>")?;
    let shape = match shape.tag_name().name() {
        "box" => {
            let s = numbers(shape, "size", 3)?;
            Shape::Box { half: Vector3::new(s[0], s[1], s[2]) / 2.0 }
        }
        "sphere" => Shape::Sphere { radius: numbers(shape, "radius", 1)?[0] },
        "cylinder" => Shape::Cylinder {
            radius: numbers(shape, "radius", 1)?[0],
            half_length: numbers(shape, "length", 1)?[0] / 2.0,
        },
        "capsule" => Shape::Capsule {
            radius: numbers(shape, "radius", 1)?[0],
            half_length: numbers(shape, "length", 1)?[0] / 2.0,
        },
        "mesh" => {
            let name = shape.attribute("filename").ok_or("a <mesh> without filename")?;
            let file = resolve_mesh(name, base).ok_or_else(|| format!("mesh file `{name}` not found"))?;
            let ext = file.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
            if !matches!(ext.as_str(), "stl" | "obj") {
                return Err(format!("mesh `{name}`: MuJoCo reads STL and OBJ, not `.{ext}`"));
            }
            let scale = match shape.attribute("scale").map(|s| s.split_whitespace().count()) {
                None => [1.0; 3],
                Some(1) => [numbers(shape, "scale", 1)?[0]; 3],
                Some(_) => {
                    let s = numbers(shape, "scale", 3)?;
                    [s[0], s[1], s[2]]
                }
            };
            Shape::Mesh { file, scale }
        }
        other => return Err(format!("unknown geometry <{other}>")),
    };
    let rgba = g
        .children()
        .find(|n| n.has_tag_name("material"))
        .and_then(|m| color(m).or_else(|| m.attribute("name").and_then(|n| materials.get(n).copied())));
    Ok(Geom {
        name: g.attribute("name").unwrap_or("").to_owned(),
        body: link.to_owned(),
        placement,
        shape,
        collision: g.has_tag_name("collision"),
        rgba,
    })
}

/// A mesh `filename`: `package://PKG/rest` (PKG an ancestor folder of the URDF, or a folder in
/// one), `file://path`, or a path relative to the URDF; `None` when no such file exists.
fn resolve_mesh(name: &str, base: &Path) -> Option<PathBuf> {
    if let Some(rest) = name.strip_prefix("package://") {
        let (package, rest) = rest.split_once('/')?;
        for dir in base.ancestors() {
            if dir.file_name().is_some_and(|n| n == package) && dir.join(rest).is_file() {
                return Some(dir.join(rest));
            }
            if dir.join(package).join(rest).is_file() {
                return Some(dir.join(package).join(rest));
            }
        }
        return None;
    }
    let path = Path::new(name.strip_prefix("file://").unwrap_or(name));
    let path = if path.is_absolute() { path.to_owned() } else { base.join(path) };
    path.is_file().then_some(path)
}
