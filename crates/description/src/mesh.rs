//! Triangle meshes (STL, OBJ or inline MJCF vertices) and their mass properties, computed the
//! way MuJoCo's compiler computes them, so that a body whose mass comes from mesh geoms gets
//! MuJoCo's mass, centre of mass and inertia.
//!
//! The steps, in MuJoCo's order (its documentation of `<mesh>`, "processing steps", and
//! `src/user/user_mesh.cc`):
//! 1. vertices are single precision as read (STL is `f32`; OBJ numbers are read as `f64` and
//!    rounded to `f32`, as tinyobjloader's `real_t = float` does); they are widened to `f64`;
//! 2. `refpos` is subtracted, the points are rotated by the conjugate of `refquat`
//!    (normalised), then multiplied by `scale` per axis; a scale with a negative product
//!    mirrors the mesh, so every face's winding is reversed;
//! 3. the face centroid `c_f` is the area-weighted mean of the triangle centres (a triangle
//!    whose doubled area is below 1e-15 has area 0);
//! 4. volume and centre of mass: each triangle and `c_f` make a pyramid of signed volume
//!    `((t − c_f) · n) A / 3` (`t` its centre, `n` its unit normal, `A` its area) and centre
//!    `3/4 t + 1/4 c_f`; `legacy` (MuJoCo's default) takes each volume's absolute value,
//!    `exact` keeps the sign, `shell` uses the areas instead of volumes;
//! 5. inertia about that centre of mass: the pyramids again, now with their apex at the centre
//!    of mass, each adding `V/20 · (2 Σ v_i v_iᵀ + Σ_{i≠j} v_i v_jᵀ)` to the second moments
//!    (`V/12` and `A` for `shell`); the volume found in this pass (absolute values again for
//!    `legacy`) is the mesh's volume;
//! 6. the principal moments (sorted, largest first) must be positive and satisfy the triangle
//!    inequality (relative slack 1e-6, absolute 1e-9); the "equivalent inertia box" has half
//!    sizes `½ √(6 (I_j + I_k − I_i) / V)`.
//!
//! A geom of such a mesh weighs `density · V` (or its `mass`) and has, about its centre of
//! mass, the inertia of a uniform box of those half sizes, in the principal frame. `convex`
//! (the hull's volume and inertia) is not computed here: such a mesh is refused with a clear
//! error.

use std::path::Path;

use nalgebra::{Matrix3, UnitQuaternion, Vector3};

/// `mjMINVAL` of MuJoCo: areas, lengths and volumes below it count as zero.
const MIN_VALUE: f64 = 1e-15;

/// How the mass of a mesh is distributed (MJCF `<mesh inertia>`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum MeshInertia {
    /// Each pyramid's volume counted positive (MuJoCo's default; overcounts concave meshes).
    Legacy,
    /// Signed pyramid volumes: exact for a closed, consistently oriented mesh.
    Exact,
    /// The mass on the surface.
    Shell,
    /// The convex hull's volume (not computed here).
    Convex,
}

impl MeshInertia {
    pub(crate) fn parse(text: &str) -> Option<Self> {
        match text {
            "legacy" => Some(Self::Legacy),
            "exact" => Some(Self::Exact),
            "shell" => Some(Self::Shell),
            "convex" => Some(Self::Convex),
            _ => None,
        }
    }
}

/// Vertices (single precision, as read) and triangles of a mesh.
#[derive(Clone, Debug, Default)]
pub(crate) struct Triangles {
    pub vertices: Vec<[f32; 3]>,
    pub faces: Vec<[usize; 3]>,
}

/// Reads a binary or ASCII STL, or an OBJ (its first object; triangles and quads, a quad split
/// along its shorter diagonal as tinyobjloader does, larger polygons as a fan).
pub(crate) fn read(path: &Path) -> Result<Triangles, String> {
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
    match ext.as_str() {
        "stl" => read_stl(path),
        "obj" => read_obj(path),
        other => Err(format!("expected a mesh file ending in .stl or .obj, found extension `{other}`")),
    }
}

fn read_stl(path: &Path) -> Result<Triangles, String> {
    let mut file = std::fs::File::open(path).map_err(|e| format!("cannot read mesh `{}`: {e}", path.display()))?;
    let mesh = stl_io::read_stl(&mut file).map_err(|e| format!("cannot read STL `{}`: {e}", path.display()))?;
    Ok(Triangles {
        vertices: mesh.vertices.iter().map(|v| [v[0], v[1], v[2]]).collect(),
        faces: mesh.faces.iter().map(|f| f.vertices).collect(),
    })
}

fn read_obj(path: &Path) -> Result<Triangles, String> {
    let options = tobj::LoadOptions { triangulate: false, single_index: false, ..Default::default() };
    let (models, _) =
        tobj::load_obj(path, &options).map_err(|e| format!("cannot read OBJ `{}`: {e}", path.display()))?;
    let Some(model) = models.first() else {
        return Err(format!("OBJ `{}` holds no object", path.display()));
    };
    let m = &model.mesh;
    // rounded to single precision, as MuJoCo's reader stores them
    let vertices: Vec<[f32; 3]> =
        m.positions.chunks_exact(3).map(|p| [p[0] as f32, p[1] as f32, p[2] as f32]).collect();
    let mut faces = Vec::with_capacity(m.indices.len() / 3);
    let index = |i: u32| -> Result<usize, String> {
        let i = i as usize;
        if i < vertices.len() {
            Ok(i)
        } else {
            Err(format!("OBJ `{}`: a face uses vertex {i}, which does not exist", path.display()))
        }
    };
    let arities: Vec<u32> =
        if m.face_arities.is_empty() { vec![3; m.indices.len() / 3] } else { m.face_arities.clone() };
    let mut at = 0usize;
    for &n in &arities {
        let n = n as usize;
        let Some(poly) = m.indices.get(at..at + n) else {
            return Err(format!("OBJ `{}`: truncated face list", path.display()));
        };
        at += n;
        let poly: Vec<usize> = poly.iter().map(|&i| index(i)).collect::<Result<_, _>>()?;
        match n {
            0..=2 => continue,
            3 => faces.push([poly[0], poly[1], poly[2]]),
            4 => {
                let d = |a: usize, b: usize| {
                    let (p, q) = (vertices[poly[a]], vertices[poly[b]]);
                    (0..3).map(|k| (q[k] - p[k]) * (q[k] - p[k])).sum::<f32>()
                };
                if d(0, 2) < d(1, 3) {
                    faces.push([poly[0], poly[1], poly[2]]);
                    faces.push([poly[0], poly[2], poly[3]]);
                } else {
                    faces.push([poly[0], poly[1], poly[3]]);
                    faces.push([poly[1], poly[2], poly[3]]);
                }
            }
            _ => {
                for k in 1..n - 1 {
                    faces.push([poly[0], poly[k], poly[k + 1]]);
                }
            }
        }
    }
    Ok(Triangles { vertices, faces })
}

/// How the vertices of a mesh asset are placed before its mass properties are computed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct MeshTransform {
    pub scale: [f64; 3],
    pub refpos: [f64; 3],
    /// `[w, x, y, z]`, not necessarily normalised.
    pub refquat: [f64; 4],
}

impl Default for MeshTransform {
    fn default() -> Self {
        Self { scale: [1.0; 3], refpos: [0.0; 3], refquat: [1.0, 0.0, 0.0, 0.0] }
    }
}

/// Mass properties of a mesh at unit density, in the mesh's (transformed) coordinates.
#[derive(Clone, Copy, Debug)]
pub(crate) struct MeshProperties {
    /// Volume, or surface area for `shell`.
    pub volume: f64,
    /// Centre of mass.
    pub com: Vector3<f64>,
    /// The principal axes (mesh from principal frame, largest moment first) as MuJoCo's
    /// quaternion `[w, x, y, z]`.
    pub quat: [f64; 4],
    /// Half sizes of the equivalent inertia box, along the principal axes.
    pub box_half: Vector3<f64>,
    /// Axis-aligned bounding box of the vertices in the principal frame (origin at the
    /// centre of mass): lower and upper corners.
    pub aabb: (Vector3<f64>, Vector3<f64>),
}

/// Area (0 when degenerate), unit normal and centre of the triangle `a b c`.
fn triangle(a: &Vector3<f64>, b: &Vector3<f64>, c: &Vector3<f64>) -> (f64, Vector3<f64>, Vector3<f64>) {
    let center = Vector3::new((a.x + b.x + c.x) / 3.0, (a.y + b.y + c.y) / 3.0, (a.z + b.z + c.z) / 3.0);
    let n = (b - a).cross(&(c - a));
    let len = n.dot(&n).sqrt();
    if len < MIN_VALUE {
        return (0.0, n, center);
    }
    (0.5 * len, n / len, center)
}

/// The mass properties of `mesh` placed by `transform`, as MuJoCo's compiler computes them
/// (see the module header). The error says what is wrong with the mesh.
pub(crate) fn properties(
    mesh: &Triangles,
    transform: &MeshTransform,
    mode: MeshInertia,
) -> Result<MeshProperties, String> {
    if mode == MeshInertia::Convex {
        return Err("mesh inertia `convex` (from the convex hull) is not supported; use `legacy`, `exact` or `shell`, or give the body an <inertial>".into());
    }
    if mesh.vertices.len() < 4 {
        return Err(format!("expected at least 4 vertices, found {}", mesh.vertices.len()));
    }
    if mesh.faces.is_empty() {
        return Err(
            "expected faces, found none (a point cloud needs its convex hull, which is not computed here)".into()
        );
    }
    let q = transform.refquat;
    let refquat = nalgebra::Quaternion::new(q[0], q[1], q[2], q[3]);
    if refquat.norm().is_nan() || refquat.norm() <= MIN_VALUE {
        return Err(format!("expected a non-zero refquat, found {q:?}"));
    }
    let rotation = UnitQuaternion::from_quaternion(refquat).to_rotation_matrix().into_inner();
    let rotate = q != [1.0, 0.0, 0.0, 0.0];
    let refpos = Vector3::from(transform.refpos);
    let scale = Vector3::from(transform.scale);
    let mut vertices: Vec<Vector3<f64>> = Vec::with_capacity(mesh.vertices.len());
    for v in &mesh.vertices {
        if !v.iter().all(|x| x.is_finite()) {
            return Err(format!("expected finite vertex coordinates, found {v:?}"));
        }
        let mut p = Vector3::new(f64::from(v[0]), f64::from(v[1]), f64::from(v[2])) - refpos;
        if rotate {
            p = rotation.transpose() * p;
        }
        vertices.push(p.component_mul(&scale));
    }
    let mirrored = scale.x * scale.y * scale.z < 0.0;
    let mut faces = Vec::with_capacity(mesh.faces.len());
    for f in &mesh.faces {
        if f.iter().any(|&i| i >= vertices.len()) {
            return Err(format!("a face uses vertex {}, which does not exist", f.iter().max().unwrap_or(&0)));
        }
        faces.push(if mirrored { [f[0], f[2], f[1]] } else { *f });
    }
    let tri = |f: &[usize; 3], v: &[Vector3<f64>]| triangle(&v[f[0]], &v[f[1]], &v[f[2]]);

    // face centroid
    let (mut facecen, mut area) = (Vector3::zeros(), 0.0);
    for f in &faces {
        let (a, _, c) = tri(f, &vertices);
        facecen += c * a;
        area += a;
    }
    if area < MIN_VALUE {
        return Err(format!("mesh surface area is too small ({area:e})"));
    }
    facecen /= area;

    // volume (or area) and centre of mass
    let (mut total, mut com) = (0.0, Vector3::zeros());
    for f in &faces {
        let (a, n, c) = tri(f, &vertices);
        let mut w = match mode {
            MeshInertia::Shell => a,
            _ => (c - facecen).dot(&n) * a / 3.0,
        };
        if mode == MeshInertia::Legacy {
            w = w.abs();
        }
        total += w;
        com += (c * 3.0 / 4.0 + facecen / 4.0) * w;
    }
    if total >= MIN_VALUE {
        com /= total;
    }
    if total < MIN_VALUE {
        return Err(match (mode, total < 0.0) {
            (MeshInertia::Shell, _) => format!("mesh surface area is too small ({total:e})"),
            (_, true) => format!("mesh volume is negative ({total:e} m³): misoriented triangles"),
            _ => format!("mesh volume is too small ({total:e} m³); try inertia=\"shell\""),
        });
    }

    // second moments about the centre of mass
    let centered: Vec<Vector3<f64>> = vertices.iter().map(|v| v - com).collect();
    let pairs = [(0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)];
    let divisor = if mode == MeshInertia::Shell { 12.0 } else { 20.0 };
    let (mut p, mut volume) = ([0.0f64; 6], 0.0);
    for f in &faces {
        let (d, e, g) = (&centered[f[0]], &centered[f[1]], &centered[f[2]]);
        let (a, n, c) = triangle(d, e, g);
        let mut w = if mode == MeshInertia::Shell { a } else { c.dot(&n) * a / 3.0 };
        if mode == MeshInertia::Legacy {
            w = w.abs();
        }
        volume += w;
        for (k, &(i, j)) in pairs.iter().enumerate() {
            p[k] += w / divisor
                * (2.0 * (d[i] * d[j] + e[i] * e[j] + g[i] * g[j])
                    + d[i] * e[j]
                    + d[j] * e[i]
                    + d[i] * g[j]
                    + d[j] * g[i]
                    + e[i] * g[j]
                    + e[j] * g[i]);
        }
    }
    let inertia = Matrix3::new(p[1] + p[2], -p[3], -p[4], -p[3], p[0] + p[2], -p[5], -p[4], -p[5], p[0] + p[1]);

    // principal axes as MuJoCo finds them (largest moment first)
    let (moments, quat) = principal_axes(&inertia);
    let principal = quat_to_matrix(&quat);
    if moments[2] <= 0.0 {
        return Err(format!("expected positive principal moments, found {moments:?}"));
    }
    let (a, b, c) = (moments[0], moments[1], moments[2]);
    let violated = |x: f64, y: f64, z: f64| x + y < z * (1.0 - 1e-6) - 1e-9;
    if violated(a, b, c) || violated(a, c, b) || violated(b, c, a) {
        return Err(format!("principal moments {a:e}, {b:e}, {c:e} violate A + B ≥ C"));
    }
    let half = |x: f64, y: f64, z: f64| 0.5 * (6.0 * (y + z - x) / volume).sqrt();
    let box_half = Vector3::new(half(a, b, c), half(b, a, c), half(c, a, b));
    let (mut lo, mut hi) = (Vector3::repeat(f64::INFINITY), Vector3::repeat(f64::NEG_INFINITY));
    for v in &centered {
        let local = principal.transpose() * v;
        lo = lo.inf(&local);
        hi = hi.sup(&local);
    }
    Ok(MeshProperties { volume, com, quat, box_half, aabb: (lo, hi) })
}

/// MuJoCo's rotation matrix of a quaternion `[w, x, y, z]` (not normalised here).
pub(crate) fn quat_to_matrix(q: &[f64; 4]) -> Matrix3<f64> {
    let (q00, q01, q02, q03) = (q[0] * q[0], q[0] * q[1], q[0] * q[2], q[0] * q[3]);
    let (q11, q12, q13) = (q[1] * q[1], q[1] * q[2], q[1] * q[3]);
    let (q22, q23, q33) = (q[2] * q[2], q[2] * q[3], q[3] * q[3]);
    Matrix3::new(
        q00 + q11 - q22 - q33,
        2.0 * (q12 - q03),
        2.0 * (q13 + q02),
        2.0 * (q12 + q03),
        q00 - q11 + q22 - q33,
        2.0 * (q23 - q01),
        2.0 * (q13 - q02),
        2.0 * (q23 + q01),
        q00 - q11 - q22 + q33,
    )
}

fn quat_mul(a: &[f64; 4], b: &[f64; 4]) -> [f64; 4] {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

fn normalized(q: [f64; 4]) -> [f64; 4] {
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    if n < MIN_VALUE {
        return [1.0, 0.0, 0.0, 0.0];
    }
    q.map(|x| x / n)
}

/// The principal moments (largest first) and axes (as a quaternion) of a symmetric 3 × 3
/// matrix, found the way MuJoCo's compiler finds them: Jacobi rotations about one coordinate
/// axis at a time, accumulated in a quaternion, until the largest off-diagonal entry is below
/// 1e-12 (in the matrix's own units, kg·m² for an inertia) or the rotation's cosine above
/// 1 − 1e-12; then quarter turns sort the moments. Its result is what MuJoCo compiles, to
/// rounding, not the exact decomposition (the stop leaves up to 1e-12 off the diagonal).
pub(crate) fn principal_axes(a: &Matrix3<f64>) -> (Vector3<f64>, [f64; 4]) {
    const EPS: f64 = 1e-12;
    let mut q = [1.0, 0.0, 0.0, 0.0];
    let mut eig = [0.0; 3];
    for _ in 0..500 {
        let v = quat_to_matrix(&q);
        let d = v.transpose() * a * v;
        eig = [d[(0, 0)], d[(1, 1)], d[(2, 2)]];
        let (r, c, axis) = if d[(0, 1)].abs() > d[(0, 2)].abs() && d[(0, 1)].abs() > d[(1, 2)].abs() {
            (0, 1, 2)
        } else if d[(0, 2)].abs() > d[(1, 2)].abs() {
            (0, 2, 1)
        } else {
            (1, 2, 0)
        };
        if d[(r, c)].abs() < EPS {
            break;
        }
        let tau = (d[(c, c)] - d[(r, r)]) / (2.0 * d[(r, c)]);
        let t =
            if tau >= 0.0 { 1.0 / (tau + (1.0 + tau * tau).sqrt()) } else { -1.0 / (-tau + (1.0 + tau * tau).sqrt()) };
        let cos = 1.0 / (1.0 + t * t).sqrt();
        if cos > 1.0 - EPS {
            break;
        }
        let mut step = [0.0; 4];
        let half = (0.5 - 0.5 * cos).sqrt();
        step[axis + 1] = if tau >= 0.0 { -half } else { half };
        if axis == 1 {
            step[axis + 1] = -step[axis + 1];
        }
        step[0] = (1.0 - step[axis + 1] * step[axis + 1]).sqrt();
        q = normalized(quat_mul(&q, &normalized(step)));
    }
    for j in 0..3 {
        let j1 = j % 2;
        if eig[j1] + EPS < eig[j1 + 1] {
            eig.swap(j1, j1 + 1);
            let mut turn = [std::f64::consts::FRAC_1_SQRT_2, 0.0, 0.0, 0.0];
            turn[(j1 + 2) % 3 + 1] = std::f64::consts::FRAC_1_SQRT_2;
            q = normalized(quat_mul(&q, &turn));
        }
    }
    (Vector3::from(eig), q)
}

impl MeshProperties {
    /// Inertia of a geom of `mass` made of this mesh, about its centre of mass, in mesh
    /// coordinates (MuJoCo's equivalent-box moments, in the principal frame).
    #[cfg(test)]
    pub(crate) fn inertia(&self, mass: f64) -> Matrix3<f64> {
        let r = quat_to_matrix(&self.quat);
        r * Matrix3::from_diagonal(&self.moments(mass)) * r.transpose()
    }

    /// The principal moments of a geom of `mass` made of this mesh (along `principal`).
    pub(crate) fn moments(&self, mass: f64) -> Vector3<f64> {
        let b = self.box_half.component_mul(&self.box_half);
        Vector3::new(b.y + b.z, b.x + b.z, b.x + b.y) * (mass / 3.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A box of sides 2a × 2b × 2c centred at `o`, as 8 vertices and 12 outward triangles.
    fn cuboid(a: f32, b: f32, c: f32, o: [f32; 3]) -> Triangles {
        let mut vertices = Vec::new();
        for &z in &[-c, c] {
            for &y in &[-b, b] {
                for &x in &[-a, a] {
                    vertices.push([x + o[0], y + o[1], z + o[2]]);
                }
            }
        }
        // vertex k has bits (x, y, z) = (k & 1, k >> 1 & 1, k >> 2 & 1)
        let quads = [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]];
        let faces = quads.iter().flat_map(|q| [[q[0], q[1], q[2]], [q[0], q[2], q[3]]]).collect();
        Triangles { vertices, faces }
    }

    #[test]
    fn a_cuboid_has_the_volume_centre_and_moments_of_a_box() {
        let mesh = cuboid(0.5, 1.0, 1.5, [0.25, -1.0, 2.0]);
        for mode in [MeshInertia::Legacy, MeshInertia::Exact] {
            let p = properties(&mesh, &MeshTransform::default(), mode).unwrap();
            assert!((p.volume - 6.0).abs() < 1e-12, "{mode:?}: volume {}", p.volume);
            assert!((p.com - Vector3::new(0.25, -1.0, 2.0)).norm() < 1e-12);
            let i = p.inertia(6.0);
            let expected = Matrix3::from_diagonal(&Vector3::new(
                6.0 / 12.0 * (4.0 + 9.0),
                6.0 / 12.0 * (1.0 + 9.0),
                6.0 / 12.0 * (1.0 + 4.0),
            ));
            assert!((i - expected).amax() < 1e-12, "{mode:?}: {i}");
        }
    }

    #[test]
    fn scale_refpos_and_mirroring_move_and_stretch_the_mesh() {
        let mesh = cuboid(0.5, 0.5, 0.5, [1.0, 0.0, 0.0]);
        let t = MeshTransform { scale: [2.0, -1.0, 3.0], refpos: [1.0, 0.0, 0.0], ..Default::default() };
        let p = properties(&mesh, &t, MeshInertia::Exact).unwrap();
        assert!((p.volume - 6.0).abs() < 1e-12, "mirrored faces are re-wound: volume {}", p.volume);
        assert!(p.com.norm() < 1e-12);
        let (lo, hi) = p.aabb;
        let mut extent = [hi.x - lo.x, hi.y - lo.y, hi.z - lo.z];
        extent.sort_by(f64::total_cmp);
        assert!((extent[0] - 1.0).abs() < 1e-12 && (extent[2] - 3.0).abs() < 1e-12, "{extent:?}");
    }

    #[test]
    fn reversed_faces_have_a_negative_exact_volume_and_a_positive_legacy_one() {
        let mut mesh = cuboid(0.5, 0.5, 0.5, [0.0; 3]);
        mesh.faces.iter_mut().for_each(|f| f.swap(1, 2));
        let err = properties(&mesh, &MeshTransform::default(), MeshInertia::Exact).unwrap_err();
        assert!(err.contains("negative"), "{err}");
        let p = properties(&mesh, &MeshTransform::default(), MeshInertia::Legacy).unwrap();
        assert!((p.volume - 1.0).abs() < 1e-12);
    }

    #[test]
    fn shell_puts_the_mass_on_the_surface() {
        let mesh = cuboid(0.5, 0.5, 0.5, [0.0; 3]);
        let p = properties(&mesh, &MeshTransform::default(), MeshInertia::Shell).unwrap();
        assert!((p.volume - 6.0).abs() < 1e-12, "area {}", p.volume);
        let i = p.inertia(6.0);
        // six unit plates of mass 1: the two across x give 1/6 each, the four along it
        // 1/12 + (1/2)² each
        let expected = 2.0 / 6.0 + 4.0 * (1.0 / 12.0 + 0.25);
        assert!((i[(0, 0)] - expected).abs() < 1e-12, "{} vs {expected}", i[(0, 0)]);
    }
}
