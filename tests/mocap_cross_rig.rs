//! The same CMU take, 01_01 ("playground - forward jumps, turn around"), in two rigs: the
//! cgspeed MotionBuilder BVH (CMU's own skeleton of subject 1, 120 fps, CMU units) and the
//! CC3 retarget (Reallusion's character, 60 fps, cm, resampled by its author from 120 fps).
//! Both bundled files are the first 10 s of the originals (see tests/data/ATTRIBUTION.md).
//!
//! After mapping to 15 joints, resampling to 25 fps and aligning (a lag search in time, one
//! similarity over the whole trajectory in space), the trajectories must agree. They cannot
//! agree exactly: the CC3 character has other proportions (its head pivot stands 0.23 m
//! higher; the similarity's scale absorbs most of that, not the differing ratios of limb
//! lengths) and other joint placements (hip joint centres 4 cm further apart, the CC3 neck
//! point is a different bone), and the retarget itself moves joints to fit the new body. For
//! two rigs of one take that puts the expected error at a few centimetres per joint, far below
//! what a wrong mapping, a mirrored side, a wrong rotation order or a wrong time base gives
//! (decimetres: a 0.2 s lag during the jumps alone moves the joints by ~0.15 m).
#![cfg(feature = "tools")] // the tools build (simulator, mocap, evaluation)

use egopose::geometry::{Align, umeyama};
use egopose::skeleton::NUM_JOINTS;
use egopose::tools::mocap::bvh::read_bvh;
use egopose::tools::mocap::rig::Rig;
use egopose::tools::mocap::{Clip, ImportOptions, import_motion};
use glam::DVec3;
use std::path::Path;

fn data(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/mocap")
        .join(name)
}

fn v(p: [f32; 3]) -> DVec3 {
    DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64)
}

/// Pairs frame `k` of `a` with frame `k` of `b`; returns (MPJPE mm after one similarity over
/// all joints of all frames, root-relative MPJPE mm after one similarity of the hip-centred
/// poses, frames compared, scale).
fn compare(a: &Clip, b: &Clip, cam: bool) -> (f64, f64, usize, f64) {
    let n = a.frames.len().min(b.frames.len());
    let pick = |c: &Clip, k: usize| {
        if cam {
            c.frames[k].joints_cam
        } else {
            c.frames[k].joints_world
        }
    };
    let mut pa = Vec::with_capacity(n * NUM_JOINTS);
    let mut pb = Vec::with_capacity(n * NUM_JOINTS);
    let mut ra = Vec::with_capacity(n * NUM_JOINTS);
    let mut rb = Vec::with_capacity(n * NUM_JOINTS);
    for k in 0..n {
        let (ja, jb) = (pick(a, k), pick(b, k));
        let root = |j: &[[f32; 3]; NUM_JOINTS]| (v(j[7]) + v(j[11])) * 0.5;
        let (oa, ob) = (root(&ja), root(&jb));
        for j in 0..NUM_JOINTS {
            pa.push(v(ja[j]));
            pb.push(v(jb[j]));
            ra.push(v(ja[j]) - oa);
            rb.push(v(jb[j]) - ob);
        }
    }
    let mpjpe = |src: &[DVec3], dst: &[DVec3]| {
        let s = umeyama(src, dst, Align::Similarity).unwrap();
        let e = src
            .iter()
            .zip(dst)
            .map(|(p, q)| s.apply(*p).distance(*q))
            .sum::<f64>()
            / src.len() as f64;
        (e * 1e3, s.scale)
    };
    let (g, scale) = mpjpe(&pb, &pa);
    let (r, _) = mpjpe(&rb, &ra);
    (g, r, n, scale)
}

#[test]
fn cmu_01_01_agrees_between_the_cgspeed_and_cc3_rigs() {
    let (mb, _) = read_bvh(&data("cmu_01_01_cgspeed_10s.bvh")).unwrap();
    let (cc3, _) = read_bvh(&data("cmu_001_01_cc3_10s.bvh")).unwrap();
    let opts = ImportOptions::default();
    let a = import_motion(mb.clone(), "cgspeed", &opts).unwrap();
    assert_eq!(a.rig, Rig::CgspeedMotionBuilder);
    assert!(a.dropped_tpose, "cgspeed frame 0 is a T-pose");
    // Lag search: the CC3 clip started `lag` seconds later (positive) or earlier.
    let mut best = (f64::INFINITY, 0.0, 0.0, 0, 0.0);
    let mut at_zero = f64::NAN;
    for step in -24i32..=24 {
        let lag = step as f64 / 120.0;
        let (ca, cb) = if lag >= 0.0 {
            let o = ImportOptions {
                start_s: lag,
                ..opts
            };
            (a.clone(), import_motion(cc3.clone(), "cc3", &o).unwrap())
        } else {
            let o = ImportOptions {
                start_s: -lag,
                ..opts
            };
            (
                import_motion(mb.clone(), "cgspeed", &o).unwrap(),
                import_motion(cc3.clone(), "cc3", &opts).unwrap(),
            )
        };
        assert_eq!(cb.rig, Rig::Cc3);
        let (g, r, n, s) = compare(&ca, &cb, false);
        if step == 0 {
            at_zero = g;
        }
        if g < best.0 {
            best = (g, r, lag, n, s);
        }
    }
    let (g, r, lag, n, scale) = best;
    println!(
        "cross-rig 01_01: lag {:+.4} s, {n} frames, world MPJPE {g:.1} mm after similarity \
         (scale {scale:.3}), root-relative {r:.1} mm; at lag 0: {at_zero:.1} mm",
        lag
    );
    // The retarget keeps time within a few 120 fps frames.
    assert!(lag.abs() <= 0.05, "lag {lag}");
    assert!(n >= 240, "{n} frames overlap");
    // Tolerances (module doc): measured 47.1 mm and 41.8 mm at lag -1/120 s.
    assert!(g < 60.0, "world trajectories differ by {g:.1} mm");
    assert!(r < 55.0, "root-relative poses differ by {r:.1} mm");
    // The test can tell a wrong mapping: with left and right swapped in one rig, the same
    // comparison is far worse.
    let mut mirrored = a.clone();
    for f in &mut mirrored.frames {
        let j = f.joints_world;
        for k in 0..NUM_JOINTS {
            f.joints_world[k] = j[egopose::skeleton::MIRROR[k]];
        }
    }
    let cc3_at_lag = import_motion(cc3.clone(), "cc3", &opts).unwrap();
    let (gm, _, _, _) = compare(&mirrored, &cc3_at_lag, false);
    println!("with left/right swapped: {gm:.1} mm");
    assert!(gm > 2.0 * g, "mirrored {gm:.1} mm vs {g:.1} mm");
    // The CC3 character is taller than subject 1: the similarity shrinks it.
    assert!(scale > 0.75 && scale < 0.95, "scale {scale}");

    // Camera-frame joints: each rig has its own fitted T_head_cam, so these agree only roughly
    // (the head pivots and head-joint axes differ per rig; the fit per rig lands both near
    // mean3D). No alignment beyond the similarity that absorbs the body-size difference.
    let o = ImportOptions {
        start_s: lag.max(0.0),
        ..opts
    };
    let ca = if lag < 0.0 {
        import_motion(
            mb.clone(),
            "cgspeed",
            &ImportOptions {
                start_s: -lag,
                ..opts
            },
        )
        .unwrap()
    } else {
        a.clone()
    };
    let cb = import_motion(cc3.clone(), "cc3", &o).unwrap();
    let (gc, _, _, _) = compare(&ca, &cb, true);
    let n = ca.frames.len().min(cb.frames.len());
    let raw: f64 = (0..n)
        .map(|k| {
            (0..NUM_JOINTS)
                .map(|j| v(ca.frames[k].joints_cam[j]).distance(v(cb.frames[k].joints_cam[j])))
                .sum::<f64>()
        })
        .sum::<f64>()
        / (n * NUM_JOINTS) as f64
        * 1e3;
    println!("camera frame: {gc:.1} mm after similarity, {raw:.1} mm raw");
    // Measured 44.7 mm and 117.6 mm.
    assert!(gc < 70.0, "camera-frame joints differ by {gc:.1} mm");
    assert!(
        raw < 200.0,
        "camera-frame joints differ by {raw:.1} mm before alignment"
    );
}
