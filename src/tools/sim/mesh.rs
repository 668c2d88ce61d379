//! The skinned body: MakeHuman's CC0 base mesh posed on the 15 joints, for the renderer's
//! `--body mesh` (see [`super::render`], "Volumes").
//!
//! # What is read
//!
//! The three CC0 files in `tests/data/makehuman/` (`ATTRIBUTION.md` there): the base mesh
//! `base.obj` (its `body` group only: 13,378 quads, cut into 26,756 triangles, of which the
//! 18,606 below the head are drawn, on 9,340 vertices), the default rig
//! `default.mhskel` (whose joints are centres of vertex groups of the mesh) and its skinning
//! weights `default_weights.mhw`. The mesh is in decimetres, y up, facing +z; it is kept in
//! those axes (in metres) as the rest pose, since every transform below is built from the rest
//! joints and the posed joints by the same rule.
//!
//! # From 163 bones to our segments
//!
//! Each MakeHuman bone is assigned to one of the renderer's [`Part`]s by name (spine, pelvis and
//! root bones to the torso, `upperarm*` to the upper arm, `wrist`, `metacarpal*` and `finger*`
//! to the hand, `foot` and `toe*` to the foot, and so on; an unknown bone name is an error). A
//! vertex's weights are summed per part and the four largest kept. The head's bones (head,
//! jaw, eyes, face and tongue) are dropped with the triangles they dominate: the head is fixed
//! to the camera, and the renderer keeps drawing it as its ellipsoid, so the mesh starts at the
//! neck. Each triangle's part (the id buffer, the material, the visibility labels) is the part
//! most of its three vertices belong to.
//!
//! # Posing: one transform per segment
//!
//! Our skeleton has 15 joints and no joint rotations, so each segment's transform is built
//! from joint positions:
//! - **Pelvis and chest**: a frame of the hip line (or the shoulder line) and the spine (hip
//!   centre to shoulder centre), the same rule for the rest and the posed joints; the rotation
//!   maps the rest frame onto the posed one, and the mesh is scaled along the three axes by the
//!   ratio of the hip (shoulder) widths, the subject's relative torso depth, and the spine's
//!   length ratio `g`. The lower spine bones blend the two.
//! - **Limbs** (upper arm, forearm, hand, thigh, shin, foot, neck): the parent's rotation, then
//!   the smallest rotation that turns the rest bone (so turned) onto the posed bone, so a limb's
//!   twist follows its parent's (the joints carry no twist). The mesh is stretched along the
//!   bone to the posed bone's length and scaled across it by `g` times the subject's radius over
//!   the nominal subject's ([`Subject::nominal`]), so the sampled subjects' builds carry over.
//! - Linear blend skinning with those transforms; vertex normals are recomputed from the posed
//!   triangles every frame.
//!
//! # Rasterising through the fisheye
//!
//! Every posed vertex is projected by the calibration into the crop, and triangles are filled
//! in crop pixels with a depth buffer of the distance from the camera centre (interpolated
//! linearly in the image: a triangle spans a few pixels, so the error is far below a
//! millimetre). Back faces are culled; a triangle with a vertex that does not project, or that
//! spans more than [`MAX_TRI_SPAN`] pixels (a vertex at the camera's side, where the fisheye
//! folds), is skipped. The renderer then compares this buffer with its ray-cast room, boxes and
//! head per pixel. No allocation per frame: [`MeshFrame`] holds every buffer.
use super::render::{NUM_PARTS, Part};
use super::scene::Subject;
use crate::skeleton::{Joint, NUM_JOINTS};
use anyhow::{Context, bail};
use glam::{Mat3, Quat, Vec2, Vec3};
use std::path::{Path, PathBuf};
use std::sync::{Arc, OnceLock};

/// Influences kept per vertex.
const MAX_INFLUENCES: usize = 4;

/// MakeHuman's unit, metres.
const UNIT_M: f32 = 0.1;

/// Widest triangle drawn, crop pixels (a wider one wraps around the fisheye's edge).
pub const MAX_TRI_SPAN: f32 = 96.0;

/// The directory of the bundled MakeHuman files.
pub fn bundled_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/makehuman")
}

/// The segments that carry a transform, with the joint they start at, the point they point
/// to, their parent, and the subject's radius over the nominal subject's.
#[derive(Clone, Copy, Debug)]
enum Tip {
    Joint(Joint),
    /// The neck's top, below the camera-fixed head.
    NeckTop,
    /// The hand: the forearm continued by the subject's hand length.
    Hand,
}

const LIMBS: [(Part, Joint, Tip, Part); 13] = [
    (Part::Neck, Joint::Neck, Tip::NeckTop, Part::Chest),
    (
        Part::RUpperArm,
        Joint::RShoulder,
        Tip::Joint(Joint::RElbow),
        Part::Chest,
    ),
    (
        Part::RForearm,
        Joint::RElbow,
        Tip::Joint(Joint::RWrist),
        Part::RUpperArm,
    ),
    (Part::RHand, Joint::RWrist, Tip::Hand, Part::RForearm),
    (
        Part::LUpperArm,
        Joint::LShoulder,
        Tip::Joint(Joint::LElbow),
        Part::Chest,
    ),
    (
        Part::LForearm,
        Joint::LElbow,
        Tip::Joint(Joint::LWrist),
        Part::LUpperArm,
    ),
    (Part::LHand, Joint::LWrist, Tip::Hand, Part::LForearm),
    (
        Part::RThigh,
        Joint::RHip,
        Tip::Joint(Joint::RKnee),
        Part::Pelvis,
    ),
    (
        Part::RShin,
        Joint::RKnee,
        Tip::Joint(Joint::RAnkle),
        Part::RThigh,
    ),
    (
        Part::RFoot,
        Joint::RAnkle,
        Tip::Joint(Joint::RToe),
        Part::RShin,
    ),
    (
        Part::LThigh,
        Joint::LHip,
        Tip::Joint(Joint::LKnee),
        Part::Pelvis,
    ),
    (
        Part::LShin,
        Joint::LKnee,
        Tip::Joint(Joint::LAnkle),
        Part::LThigh,
    ),
    (
        Part::LFoot,
        Joint::LAnkle,
        Tip::Joint(Joint::LToe),
        Part::LShin,
    ),
];

/// The subject's radius of a limb over the nominal subject's.
fn radius_ratio(s: &Subject, part: Part) -> f32 {
    let n = Subject::nominal();
    let r = match part {
        Part::Neck => s.neck_r / n.neck_r,
        Part::RUpperArm | Part::LUpperArm => s.upper_arm_r / n.upper_arm_r,
        Part::RForearm | Part::LForearm => s.forearm_r / n.forearm_r,
        Part::RHand | Part::LHand => s.hand_r / n.hand_r,
        Part::RThigh | Part::LThigh => s.thigh_r / n.thigh_r,
        Part::RShin | Part::LShin => s.shin_r / n.shin_r,
        Part::RFoot | Part::LFoot => s.foot_r / n.foot_r,
        _ => 1.0,
    };
    r.clamp(0.6, 1.6)
}

/// The part whose transform moves a vertex of `label`.
const fn transform_of(label: Part) -> Part {
    match label {
        Part::Shoulders | Part::RFlank | Part::LFlank => Part::Chest,
        Part::Head => Part::Neck,
        p => p,
    }
}

/// The part of a MakeHuman bone, by name, and how its weights are split between transforms
/// when not all go to that part's: `spine03` and `spine02` between the pelvis and the chest,
/// the deltoid (`shoulder01`) between the chest and the upper arm. `None` for an unknown bone.
fn bone_part(name: &str) -> Option<(Part, &'static [(Part, f32)])> {
    use Part::*;
    const PELVIS: &[(Part, f32)] = &[(Pelvis, 1.0)];
    const LOWER: &[(Part, f32)] = &[(Pelvis, 0.67), (Chest, 0.33)];
    const MIDDLE: &[(Part, f32)] = &[(Pelvis, 0.33), (Chest, 0.67)];
    // The deltoid moves half with the arm: on the chest alone it stays out like a wing when
    // the arm hangs down from the rest pose's 45 degrees.
    const R_DELTOID: &[(Part, f32)] = &[(Chest, 0.5), (RUpperArm, 0.5)];
    const L_DELTOID: &[(Part, f32)] = &[(Chest, 0.5), (LUpperArm, 0.5)];
    let (base, right) = if let Some(b) = name.strip_suffix(".R") {
        (b, Some(true))
    } else if let Some(b) = name.strip_suffix(".L") {
        (b, Some(false))
    } else {
        (name, None)
    };
    let sided = |r: Part, l: Part| right.map(|is_r| if is_r { r } else { l });
    let starts = |p: &str| base.starts_with(p);
    let label = match base {
        "root" | "spine05" | "spine04" | "pelvis" => return Some((Pelvis, PELVIS)),
        "spine03" => return Some((Pelvis, LOWER)),
        "spine02" => return Some((Chest, MIDDLE)),
        "spine01" | "breast" | "clavicle" => Chest,
        "shoulder01" => {
            return Some((Shoulders, if right? { R_DELTOID } else { L_DELTOID }));
        }
        "neck01" | "neck02" | "neck03" => Neck,
        "upperarm01" | "upperarm02" => sided(RUpperArm, LUpperArm)?,
        "lowerarm01" | "lowerarm02" => sided(RForearm, LForearm)?,
        "wrist" => sided(RHand, LHand)?,
        "upperleg01" | "upperleg02" => sided(RThigh, LThigh)?,
        "lowerleg01" | "lowerleg02" => sided(RShin, LShin)?,
        "foot" => sided(RFoot, LFoot)?,
        _ if starts("metacarpal") || starts("finger") => sided(RHand, LHand)?,
        _ if starts("toe") => sided(RFoot, LFoot)?,
        "head" | "jaw" | "eye" => Head,
        _ if [
            "tongue",
            "special0",
            "oculi",
            "orbicularis",
            "oris",
            "risorius",
            "levator",
            "temporalis",
        ]
        .iter()
        .any(|p| starts(p)) =>
        {
            Head
        }
        _ => return None,
    };
    Some((label, &[]))
}

/// The loaded body, shared by every renderer (immutable).
#[derive(Clone, Debug)]
pub struct BodyMesh {
    /// Rest positions of the vertices the body's triangles use, metres.
    rest: Vec<Vec3>,
    /// Per vertex: (transform part, weight), weights summing to 1; unused slots weigh 0.
    influences: Vec<[(u8, f32); MAX_INFLUENCES]>,
    /// Triangles (indices into `rest`), outward counter-clockwise.
    tris: Vec<[u32; 3]>,
    /// Part of each triangle.
    tri_part: Vec<Part>,
    /// Per vertex: pattern coordinates (along the segment, across it), metres at rest.
    pattern: Vec<[f32; 2]>,
    /// The 15 joints at rest, metres.
    rest_joints: [Vec3; NUM_JOINTS],
    /// The neck's top (the head bone's start) and the middle finger's base per hand, at rest.
    rest_neck_top: Vec3,
    rest_hand_tip: [Vec3; 2],
}

/// Per-frame buffers of one renderer: the posed mesh and its raster.
#[derive(Clone, Debug)]
pub struct MeshFrame {
    /// Posed vertices (camera frame), metres.
    pub pos: Vec<Vec3>,
    /// Posed vertex normals (camera frame), not normalised.
    pub nrm: Vec<Vec3>,
    /// Crop pixel of each vertex (NaN: does not project) and its distance from the camera.
    px: Vec<Vec2>,
    dist: Vec<f32>,
    /// Per crop pixel: the nearest triangle's distance from the camera centre, metres
    /// (infinite: no triangle).
    pub zbuf: Vec<f32>,
    /// Per crop pixel: that triangle's index (meaningless where `zbuf` is infinite).
    pub tri: Vec<u32>,
    /// Per crop pixel: that triangle's barycentric weights of its second and third vertex.
    pub bary: Vec<[f32; 2]>,
}

fn read(path: &Path) -> anyhow::Result<String> {
    std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))
}

impl BodyMesh {
    /// Loads `base.obj`, `default.mhskel` and `default_weights.mhw` from `dir`.
    pub fn load(dir: &Path) -> anyhow::Result<BodyMesh> {
        let obj_path = dir.join("base.obj");
        let obj = read(&obj_path)?;
        let mut verts: Vec<Vec3> = Vec::with_capacity(20_000);
        let mut quads: Vec<[u32; 4]> = Vec::new();
        let mut tris_in: Vec<[u32; 3]> = Vec::new();
        let mut in_body = false;
        for (ln, line) in obj.lines().enumerate() {
            let bad = |what: &str| anyhow::anyhow!("{}:{}: {what}", obj_path.display(), ln + 1);
            let mut it = line.split_ascii_whitespace();
            match it.next() {
                Some("v") => {
                    let mut c = [0.0f32; 3];
                    for x in &mut c {
                        *x = it
                            .next()
                            .and_then(|t| t.parse().ok())
                            .filter(|x: &f32| x.is_finite())
                            .ok_or_else(|| bad("a vertex needs three finite coordinates"))?;
                    }
                    verts.push(Vec3::from(c) * UNIT_M);
                }
                Some("g") => in_body = it.next() == Some("body"),
                Some("f") if in_body => {
                    let mut idx = [0u32; 4];
                    let mut n = 0;
                    for t in it {
                        let v: u32 = t
                            .split('/')
                            .next()
                            .and_then(|s| s.parse().ok())
                            .filter(|&v| v >= 1)
                            .ok_or_else(|| bad("a face index must be a positive integer"))?;
                        if n == 4 {
                            return Err(bad("faces of more than four vertices are not read"));
                        }
                        idx[n] = v - 1;
                        n += 1;
                    }
                    match n {
                        3 => tris_in.push([idx[0], idx[1], idx[2]]),
                        4 => quads.push(idx),
                        _ => return Err(bad("a face needs three or four vertices")),
                    }
                }
                _ => {}
            }
        }
        for q in &quads {
            tris_in.push([q[0], q[1], q[2]]);
            tris_in.push([q[0], q[2], q[3]]);
        }
        if tris_in.is_empty() {
            bail!("{}: no faces in group `body`", obj_path.display());
        }
        if let Some(t) = tris_in
            .iter()
            .flatten()
            .find(|&&v| v as usize >= verts.len())
        {
            bail!(
                "{}: face index {} beyond the {} vertices",
                obj_path.display(),
                t + 1,
                verts.len()
            );
        }

        // The rig: joint positions are centres of vertex groups.
        let skel_path = dir.join("default.mhskel");
        let skel: serde_json::Value = serde_json::from_str(&read(&skel_path)?)
            .with_context(|| format!("parsing {}", skel_path.display()))?;
        let joint = |name: &str| -> anyhow::Result<Vec3> {
            let list = skel["joints"][name]
                .as_array()
                .with_context(|| format!("{}: no joint {name}", skel_path.display()))?;
            let mut sum = Vec3::ZERO;
            for v in list {
                let i = v
                    .as_u64()
                    .filter(|&i| (i as usize) < verts.len())
                    .with_context(|| {
                        format!("{}: joint {name}: bad vertex", skel_path.display())
                    })?;
                sum += verts[i as usize];
            }
            if list.is_empty() {
                bail!("{}: joint {name} has no vertices", skel_path.display());
            }
            Ok(sum / list.len() as f32)
        };
        let head = |bone: &str| joint(&format!("{bone}____head"));
        let mut rest_joints = [Vec3::ZERO; NUM_JOINTS];
        for j in Joint::ALL {
            let bone = match j {
                Joint::Neck => "neck01",
                Joint::RShoulder => "upperarm01.R",
                Joint::RElbow => "lowerarm01.R",
                Joint::RWrist => "wrist.R",
                Joint::LShoulder => "upperarm01.L",
                Joint::LElbow => "lowerarm01.L",
                Joint::LWrist => "wrist.L",
                Joint::RHip => "upperleg01.R",
                Joint::RKnee => "lowerleg01.R",
                Joint::RAnkle => "foot.R",
                // The ball of the foot, as the mocap's toe-base joint.
                Joint::RToe => "toe3-1.R",
                Joint::LHip => "upperleg01.L",
                Joint::LKnee => "lowerleg01.L",
                Joint::LAnkle => "foot.L",
                Joint::LToe => "toe3-1.L",
            };
            rest_joints[j as usize] = head(bone)?;
        }
        let rest_neck_top = head("head")?;
        let rest_hand_tip = [head("finger3-1.R")?, head("finger3-1.L")?];

        // Weights, collapsed onto parts.
        let w_path = dir.join("default_weights.mhw");
        let wj: serde_json::Value = serde_json::from_str(&read(&w_path)?)
            .with_context(|| format!("parsing {}", w_path.display()))?;
        let weights = wj["weights"]
            .as_object()
            .with_context(|| format!("{}: no `weights` object", w_path.display()))?;
        let nv = verts.len();
        let mut xf_w = vec![[0.0f32; NUM_PARTS]; nv];
        let mut label_w = vec![[0.0f32; NUM_PARTS]; nv];
        for (bone, list) in weights {
            let (label, split) = bone_part(bone).with_context(|| {
                format!(
                    "{}: bone {bone:?} has no part (see mesh::bone_part)",
                    w_path.display()
                )
            })?;
            let list = list
                .as_array()
                .with_context(|| format!("{}: bone {bone}: not a list", w_path.display()))?;
            for e in list {
                let (Some(i), Some(w)) = (e[0].as_u64(), e[1].as_f64()) else {
                    bail!("{}: bone {bone}: bad entry {e}", w_path.display());
                };
                let (i, w) = (i as usize, w as f32);
                if i >= nv || !w.is_finite() || w < 0.0 {
                    bail!("{}: bone {bone}: bad entry {e}", w_path.display());
                }
                label_w[i][label as usize] += w;
                if split.is_empty() {
                    xf_w[i][transform_of(label) as usize] += w;
                } else {
                    for &(p, f) in split {
                        xf_w[i][p as usize] += w * f;
                    }
                }
            }
        }
        let argmax = |w: &[f32; NUM_PARTS]| {
            let mut best = 0;
            for k in 1..NUM_PARTS {
                if w[k] > w[best] {
                    best = k;
                }
            }
            (w[best] > 0.0).then_some(Part::ALL[best])
        };

        // Keep the triangles whose vertices are weighted and that are not the head's.
        let mut remap = vec![u32::MAX; nv];
        let mut rest = Vec::new();
        let mut influences = Vec::new();
        let mut labels = Vec::new();
        let mut tris = Vec::new();
        let mut tri_part = Vec::new();
        for t in &tris_in {
            let l: [Option<Part>; 3] = t.map(|v| argmax(&label_w[v as usize]));
            let [Some(a), Some(b), Some(c)] = l else {
                continue;
            };
            let part = if b == c && a != b { b } else { a };
            if part == Part::Head {
                continue;
            }
            let mut out = [0u32; 3];
            for (o, &v) in out.iter_mut().zip(t) {
                let v = v as usize;
                if remap[v] == u32::MAX {
                    remap[v] = rest.len() as u32;
                    rest.push(verts[v]);
                    let mut order: [usize; NUM_PARTS] = core::array::from_fn(|k| k);
                    order.sort_by(|&x, &y| xf_w[v][y].total_cmp(&xf_w[v][x]));
                    let total: f32 = order[..MAX_INFLUENCES].iter().map(|&k| xf_w[v][k]).sum();
                    influences.push(core::array::from_fn(|k| {
                        let p = order[k];
                        (p as u8, xf_w[v][p] / total)
                    }));
                    labels.push(argmax(&label_w[v]).unwrap_or(Part::Chest));
                }
                *o = remap[v];
            }
            tris.push(out);
            tri_part.push(part);
        }

        // Outward winding: the closed-ish body's signed volume is positive.
        let vol: f32 = tris
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| rest[i as usize]);
                a.dot(b.cross(c))
            })
            .sum();
        if vol < 0.0 {
            for t in &mut tris {
                t.swap(1, 2);
            }
        }

        let mut mesh = BodyMesh {
            rest,
            influences,
            tris,
            tri_part,
            pattern: Vec::new(),
            rest_joints,
            rest_neck_top,
            rest_hand_tip,
        };
        mesh.pattern = mesh.pattern_coords(&labels);
        Ok(mesh)
    }

    /// Loads the bundled files ([`bundled_dir`]).
    pub fn bundled() -> anyhow::Result<BodyMesh> {
        let dir = bundled_dir();
        BodyMesh::load(&dir).with_context(|| format!("the body mesh in {}", dir.display()))
    }

    /// The bundled body, loaded once per process and shared.
    pub fn shared() -> anyhow::Result<Arc<BodyMesh>> {
        static SHARED: OnceLock<Result<Arc<BodyMesh>, String>> = OnceLock::new();
        SHARED
            .get_or_init(|| {
                BodyMesh::bundled()
                    .map(Arc::new)
                    .map_err(|e| format!("{e:#}"))
            })
            .clone()
            .map_err(|e| anyhow::anyhow!(e))
    }

    /// Number of vertices and triangles drawn.
    pub fn size(&self) -> (usize, usize) {
        (self.rest.len(), self.tris.len())
    }

    /// The 15 joints of the rest pose, metres (MakeHuman's axes: y up, facing +z).
    pub fn rest_joints(&self) -> &[Vec3; NUM_JOINTS] {
        &self.rest_joints
    }

    /// The part of each triangle.
    pub fn tri_part(&self, tri: usize) -> Part {
        self.tri_part[tri]
    }

    /// The vertices of triangle `tri`.
    pub fn tri(&self, tri: usize) -> [u32; 3] {
        self.tris[tri]
    }

    /// Pattern coordinates of vertex `v`.
    pub fn pattern(&self, v: usize) -> [f32; 2] {
        self.pattern[v]
    }

    /// Buffers for posing and rasterising at crop side `side`.
    pub fn frame(&self, side: usize) -> MeshFrame {
        let n = self.rest.len();
        MeshFrame {
            pos: vec![Vec3::ZERO; n],
            nrm: vec![Vec3::ZERO; n],
            px: vec![Vec2::ZERO; n],
            dist: vec![0.0; n],
            zbuf: vec![f32::INFINITY; side * side],
            tri: vec![0; side * side],
            bary: vec![[0.0; 2]; side * side],
        }
    }

    /// Pattern coordinates per vertex: along the segment and around it (arc length at the
    /// segment's mean radius) for limbs; up the spine and along the shoulder line for the torso.
    fn pattern_coords(&self, labels: &[Part]) -> Vec<[f32; 2]> {
        let j = &self.rest_joints;
        let jp = |k: Joint| j[k as usize];
        let hc = (jp(Joint::RHip) + jp(Joint::LHip)) * 0.5;
        let sc = (jp(Joint::RShoulder) + jp(Joint::LShoulder)) * 0.5;
        let torso = torso_frame(jp(Joint::RShoulder), jp(Joint::LShoulder), hc, sc);
        self.rest
            .iter()
            .zip(labels)
            .map(|(&v, &part)| {
                let Some(&(_, a, tip, _)) = LIMBS.iter().find(|l| l.0 == part) else {
                    let d = v - hc;
                    return [d.dot(torso.z_axis), d.dot(torso.x_axis)];
                };
                let a = jp(a);
                let b = self.rest_tip(tip, part);
                let u = (b - a).normalize_or(Vec3::Y);
                let (e1, e2) = u.any_orthonormal_pair();
                let d = v - a;
                let radial = d - u * d.dot(u);
                [
                    d.dot(u),
                    radial.dot(e2).atan2(radial.dot(e1)) * radial.length(),
                ]
            })
            .collect()
    }

    fn rest_tip(&self, tip: Tip, part: Part) -> Vec3 {
        match tip {
            Tip::Joint(k) => self.rest_joints[k as usize],
            Tip::NeckTop => self.rest_neck_top,
            Tip::Hand => self.rest_hand_tip[usize::from(part == Part::LHand)],
        }
    }

    /// Poses the mesh on `joints` (camera frame) for subject `s`, with the neck's top at
    /// `neck_top`, into `f.pos` and `f.nrm`.
    pub fn pose(
        &self,
        joints: &[Vec3; NUM_JOINTS],
        neck_top: Vec3,
        s: &Subject,
        f: &mut MeshFrame,
    ) {
        let xf = self.transforms(joints, neck_top, s);
        for ((p, v), inf) in f.pos.iter_mut().zip(&self.rest).zip(&self.influences) {
            let mut acc = Vec3::ZERO;
            for &(k, w) in inf {
                if w > 0.0 {
                    let (m, a_r, a_p) = &xf[k as usize];
                    acc += (*m * (*v - *a_r) + *a_p) * w;
                }
            }
            *p = acc;
        }
        f.nrm.iter_mut().for_each(|n| *n = Vec3::ZERO);
        for t in &self.tris {
            let [a, b, c] = t.map(|i| f.pos[i as usize]);
            let n = (b - a).cross(c - a);
            for &i in t {
                f.nrm[i as usize] += n;
            }
        }
    }

    /// Per part: (linear map, rest anchor, posed anchor), `v' = M (v − a_rest) + a_pose`.
    fn transforms(
        &self,
        j: &[Vec3; NUM_JOINTS],
        neck_top: Vec3,
        s: &Subject,
    ) -> [(Mat3, Vec3, Vec3); NUM_PARTS] {
        let r = &self.rest_joints;
        let g_ = |a: &[Vec3; NUM_JOINTS], k: Joint| a[k as usize];
        let (hc_r, sc_r) = (
            (g_(r, Joint::RHip) + g_(r, Joint::LHip)) * 0.5,
            (g_(r, Joint::RShoulder) + g_(r, Joint::LShoulder)) * 0.5,
        );
        let (hc_p, sc_p) = (
            (g_(j, Joint::RHip) + g_(j, Joint::LHip)) * 0.5,
            (g_(j, Joint::RShoulder) + g_(j, Joint::LShoulder)) * 0.5,
        );
        let g = ((sc_p - hc_p).length() / (sc_r - hc_r).length()).clamp(0.7, 1.4);
        let depth = (s.torso_half_depth / Subject::nominal().torso_half_depth).clamp(0.7, 1.3) * g;
        let width = |a: &[Vec3; NUM_JOINTS], x: Joint, y: Joint| (g_(a, x) - g_(a, y)).length();
        let mut out = [(Mat3::IDENTITY, Vec3::ZERO, Vec3::ZERO); NUM_PARTS];
        let mut rot = [Mat3::IDENTITY; NUM_PARTS];
        for (part, x, y, anchor_r, anchor_p) in [
            (Part::Pelvis, Joint::RHip, Joint::LHip, hc_r, hc_p),
            (Part::Chest, Joint::RShoulder, Joint::LShoulder, sc_r, sc_p),
        ] {
            let f_r = torso_frame(g_(r, x), g_(r, y), hc_r, sc_r);
            let f_p = torso_frame(g_(j, x), g_(j, y), hc_p, sc_p);
            let k = Vec3::new((width(j, x, y) / width(r, x, y)).clamp(0.6, 1.6), depth, g);
            rot[part as usize] = f_p * f_r.transpose();
            out[part as usize] = (
                f_p * Mat3::from_diagonal(k) * f_r.transpose(),
                anchor_r,
                anchor_p,
            );
        }
        for (part, a, tip, parent) in LIMBS {
            let a_r = g_(r, a);
            let b_r = self.rest_tip(tip, part);
            let a_p = g_(j, a);
            let b_p = match tip {
                Tip::Joint(k) => g_(j, k),
                Tip::NeckTop => neck_top,
                Tip::Hand => {
                    let e = if part == Part::RHand {
                        Joint::RElbow
                    } else {
                        Joint::LElbow
                    };
                    let dir = (a_p - g_(j, e)).normalize_or(rot[parent as usize] * Vec3::NEG_Y);
                    a_p + dir * s.hand_len
                }
            };
            let (d_r, d_p) = (b_r - a_r, b_p - a_p);
            let u_r = d_r.normalize_or(Vec3::Y);
            let from = rot[parent as usize] * u_r;
            let u_p = d_p.normalize_or(from);
            let turn = Mat3::from_quat(Quat::from_rotation_arc(from, u_p));
            let rp = turn * rot[parent as usize];
            rot[part as usize] = rp;
            let k_ax = (d_p.length() / d_r.length()).clamp(0.3, 3.0);
            let k_rad = g * radius_ratio(s, part);
            let along = Mat3::from_cols(u_r * u_r.x, u_r * u_r.y, u_r * u_r.z);
            let stretch = Mat3::from_diagonal(Vec3::splat(k_rad)) + along * (k_ax - k_rad);
            out[part as usize] = (rp * stretch, a_r, a_p);
        }
        for p in Part::ALL {
            let t = transform_of(p);
            if t != p {
                out[p as usize] = out[t as usize];
            }
        }
        out
    }

    /// Projects `f.pos` with `project` (camera frame to crop pixels) and fills `f.zbuf`,
    /// `f.tri` and `f.bary` for a `side x side` crop.
    pub fn raster(&self, f: &mut MeshFrame, side: usize, project: impl Fn(Vec3) -> Option<Vec2>) {
        for ((p, px), d) in f.pos.iter().zip(&mut f.px).zip(&mut f.dist) {
            *d = p.length();
            *px = project(*p).unwrap_or(Vec2::NAN);
        }
        f.zbuf.iter_mut().for_each(|z| *z = f32::INFINITY);
        let hi = side as f32 - 1.0;
        for (k, t) in self.tris.iter().enumerate() {
            let [i0, i1, i2] = t.map(|i| i as usize);
            let (p0, p1, p2) = (f.pos[i0], f.pos[i1], f.pos[i2]);
            if (p1 - p0).cross(p2 - p0).dot(p0) >= 0.0 {
                continue; // back face
            }
            let (s0, s1, s2) = (f.px[i0], f.px[i1], f.px[i2]);
            if !(s0.is_finite() && s1.is_finite() && s2.is_finite()) {
                continue;
            }
            let lo_v = s0.min(s1).min(s2);
            let hi_v = s0.max(s1).max(s2);
            if (hi_v - lo_v).max_element() > MAX_TRI_SPAN || hi_v.x < 0.0 || hi_v.y < 0.0 {
                continue;
            }
            let area = edge(s0, s1, s2);
            if area.abs() < 1e-12 {
                continue;
            }
            let inv = 1.0 / area;
            let (d0, d1, d2) = (f.dist[i0], f.dist[i1], f.dist[i2]);
            let x0 = lo_v.x.max(0.0).ceil() as usize;
            let y0 = lo_v.y.max(0.0).ceil() as usize;
            let x1 = hi_v.x.min(hi).floor();
            let y1 = hi_v.y.min(hi).floor();
            if x1 < 0.0 || y1 < 0.0 {
                continue;
            }
            for y in y0..=y1 as usize {
                for x in x0..=x1 as usize {
                    let q = Vec2::new(x as f32, y as f32);
                    let w1 = edge(s2, s0, q) * inv;
                    let w2 = edge(s0, s1, q) * inv;
                    let w0 = 1.0 - w1 - w2;
                    if w0 < 0.0 || w1 < 0.0 || w2 < 0.0 {
                        continue;
                    }
                    let z = w0 * d0 + w1 * d1 + w2 * d2;
                    let i = y * side + x;
                    if z < f.zbuf[i] {
                        f.zbuf[i] = z;
                        f.tri[i] = k as u32;
                        f.bary[i] = [w1, w2];
                    }
                }
            }
        }
    }
}

/// Twice the signed area of (a, b, c).
#[inline(always)]
fn edge(a: Vec2, b: Vec2, c: Vec2) -> f32 {
    (b - a).perp_dot(c - a)
}

/// Columns (right, forward, up) of the torso frame of a left-right pair `r`, `l` (hips or
/// shoulders) and the spine from `hc` to `sc`.
fn torso_frame(r: Vec3, l: Vec3, hc: Vec3, sc: Vec3) -> Mat3 {
    let up = (sc - hc).normalize_or(Vec3::Y);
    let right0 = (r - l).normalize_or(up.any_orthonormal_vector());
    let right = (right0 - up * right0.dot(up)).normalize_or(up.any_orthonormal_vector());
    Mat3::from_cols(right, right.cross(up), up)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mesh() -> BodyMesh {
        BodyMesh::bundled().unwrap()
    }

    #[test]
    fn every_bone_has_a_part_and_the_head_is_dropped() {
        let m = mesh();
        let (nv, nt) = m.size();
        // 26,756 triangles in the `body` group; the head's 8,150 go.
        assert_eq!((nv, nt), (9_340, 18_606), "vertices, triangles");
        assert!(m.tri_part.iter().all(|&p| p != Part::Head));
        // Every part with a transform draws some triangles.
        for p in [
            Part::Pelvis,
            Part::Chest,
            Part::Neck,
            Part::RUpperArm,
            Part::LForearm,
            Part::RHand,
            Part::LThigh,
            Part::RShin,
            Part::LFoot,
        ] {
            let n = m.tri_part.iter().filter(|&&q| q == p).count();
            assert!(n > 100, "{p:?}: {n} triangles");
        }
        for inf in &m.influences {
            let s: f32 = inf.iter().map(|x| x.1).sum();
            assert!((s - 1.0).abs() < 1e-4);
        }
        assert!(bone_part("nose.L").is_none());
    }

    #[test]
    fn rest_joints_are_a_standing_human_and_sides_are_ours() {
        let m = mesh();
        let j = m.rest_joints();
        let p = |k: Joint| j[k as usize];
        // MakeHuman's left is +x; its .L bones are the wearer's left.
        assert!(p(Joint::LShoulder).x > 0.1 && p(Joint::RShoulder).x < -0.1);
        assert!(p(Joint::LHip).x > 0.05 && p(Joint::RHip).x < -0.05);
        let height = p(Joint::Neck).y - p(Joint::LAnkle).y;
        assert!((1.2..1.6).contains(&height), "neck above ankle {height} m");
        let thigh = (p(Joint::LHip) - p(Joint::LKnee)).length();
        assert!((0.35..0.5).contains(&thigh), "thigh {thigh} m");
    }

    #[test]
    fn posing_on_the_rest_joints_gives_the_rest_mesh() {
        let m = mesh();
        let mut f = m.frame(8);
        let s = Subject::nominal();
        m.pose(m.rest_joints(), m.rest_neck_top, &s, &mut f);
        // The hands are rebuilt from the forearm and the nominal hand length, and the neck and
        // limbs keep their nominal radii, so only the hands may move much.
        let mut worst: f32 = 0.0;
        for (v, (p, inf)) in m.rest.iter().zip(f.pos.iter().zip(&m.influences)) {
            let hand = inf
                .iter()
                .any(|&(k, w)| w > 0.0 && (k == Part::RHand as u8 || k == Part::LHand as u8));
            if !hand {
                worst = worst.max((*v - *p).length());
            }
        }
        assert!(worst < 1e-3, "moved by {worst} m");
    }

    #[test]
    fn a_bent_elbow_moves_the_forearm_and_not_the_thigh() {
        let m = mesh();
        let mut f0 = m.frame(8);
        let mut f1 = m.frame(8);
        let s = Subject::nominal();
        let mut j = *m.rest_joints();
        m.pose(&j, m.rest_neck_top, &s, &mut f0);
        // Fold the right forearm up by 90 degrees about the elbow.
        let e = j[Joint::RElbow as usize];
        let w = j[Joint::RWrist as usize];
        let axis = (w - e).cross(Vec3::Y).normalize();
        j[Joint::RWrist as usize] = e + Quat::from_axis_angle(axis, 1.5) * (w - e);
        m.pose(&j, m.rest_neck_top, &s, &mut f1);
        let moved = |part: Part| {
            let mut n = 0;
            let mut tot = 0;
            for (k, t) in m.tris.iter().enumerate() {
                if m.tri_part[k] == part {
                    tot += 1;
                    let i = t[0] as usize;
                    if (f0.pos[i] - f1.pos[i]).length() > 0.02 {
                        n += 1;
                    }
                }
            }
            n as f32 / tot as f32
        };
        assert!(moved(Part::RForearm) > 0.6, "{}", moved(Part::RForearm));
        assert_eq!(moved(Part::LThigh), 0.0);
        assert_eq!(moved(Part::Chest), 0.0);
    }
}
