//! The segment solver on seeded random priors (plausible camera-frame poses around `mean3D`):
//! recovery from synthetic heatmaps and keypoints, determinism, the global frame round trip,
//! the no-prior ablation, the Cholesky fallback, and every flagged bad input.
#![allow(clippy::needless_range_loop)] // (frame, joint, axis) index math reads plainer

mod prior_support;

use egopose::camera::{Calibration, CropMap};
use egopose::prior::{C, J, Scratch, Segment, SegmentJacobian, SeqVae, T};
use egopose::solve::{
    Config, HeatmapError, HeatmapView, NO_PRIOR_DIM, NoPrior, Observation, Prior, Solver, Status,
    Weights, from_canonical, to_canonical,
};
use glam::Vec3;
use prior_support::{Lcg, Net};

const H: usize = 8;
const D: usize = 6;
const SIDE: usize = 64;

fn mean_err(a: &Segment, b: &Segment) -> f32 {
    let mut s = 0.0;
    for (fa, fb) in a.iter().zip(b) {
        for (pa, pb) in fa.iter().zip(fb) {
            s += (Vec3::from(*pa) - Vec3::from(*pb)).length();
        }
    }
    s / (T * J) as f32
}

fn noisy(seg: &Segment, amp: f32, seed: u64) -> Segment {
    let mut g = Lcg(seed);
    seg.map(|f| f.map(|p| p.map(|v| v + amp * g.next())))
}

/// Unit-peak Gaussian heatmaps (sigma in heatmap cells) around the projections of `seg`.
fn heatmaps(calib: &Calibration, crop: CropMap, seg: &Segment, sigma: f32) -> Vec<f32> {
    let mut data = vec![0.0f32; T * J * SIDE * SIDE];
    let view = HeatmapView::new(&data, SIDE, crop).unwrap();
    let mut centres = Vec::new();
    for f in seg {
        for p in f {
            let px = calib.project(Vec3::from(*p)).expect("in view");
            centres.push(view.to_heatmap(px));
        }
    }
    for (k, c) in centres.iter().enumerate() {
        let m = &mut data[k * SIDE * SIDE..(k + 1) * SIDE * SIDE];
        for r in 0..SIDE {
            for col in 0..SIDE {
                let d2 = (col as f32 - c.x).powi(2) + (r as f32 - c.y).powi(2);
                m[r * SIDE + col] = (-d2 / (2.0 * sigma * sigma)).exp();
            }
        }
    }
    data
}

struct Setup {
    net: Net,
    truth: Segment,
    detected: Segment,
}

fn setup(seed: u64) -> Setup {
    let net = Net::random(H, D, 0.2, seed);
    let vae: SeqVae<'_, H, D> = net.vae();
    let mut g = Lcg(seed + 1);
    let z: [f32; D] = core::array::from_fn(|_| g.next());
    let mut truth = [[[0.0; 3]; J]; T];
    vae.decode(&z, &mut Scratch::new(), &mut truth);
    let detected = noisy(&truth, 0.05, seed + 2);
    Setup {
        net,
        truth,
        detected,
    }
}

fn cfg(w: Weights, iterations: u32) -> Config {
    Config {
        weights: w,
        iterations,
        ..Config::DEFAULT
    }
}

#[test]
fn heatmap_solve_recovers_a_segment_in_the_prior() {
    let calib = Calibration::default_egowholemocap();
    let crop = CropMap::new(&calib, 4 * SIDE as u32);
    for seed in [1u64, 2, 3] {
        let s = setup(seed);
        let maps = heatmaps(&calib, crop, &s.truth, 1.5);
        let obs = Observation::Heatmaps {
            calib: &calib,
            maps: HeatmapView::new(&maps, SIDE, crop).unwrap(),
        };
        let mut solver = Solver::new(s.net.vae::<H, D>());
        let mut out = [[[0.0; 3]; J]; T];
        let rep = solver.solve(&s.detected, &obs, &cfg(Weights::PAPER, 10), &mut out);
        assert_eq!(rep.status, Status::Solved);
        assert!(
            rep.accepted > 0 && rep.cost_final < rep.cost_initial,
            "{rep:?}"
        );
        let (before, after) = (mean_err(&s.detected, &s.truth), mean_err(&out, &s.truth));
        assert!(
            after < 0.5 * before,
            "seed {seed}: {before} m -> {after} m ({rep:?})"
        );
    }
}

#[test]
fn keypoint_ablation_recovers_a_segment_in_the_prior() {
    let calib = Calibration::default_egowholemocap();
    let s = setup(4);
    let kp: [[[f32; 2]; J]; T] = s
        .truth
        .map(|f| f.map(|p| calib.project(Vec3::from(p)).unwrap().to_array()));
    let obs = Observation::Keypoints {
        calib: &calib,
        pixels: &kp,
    };
    let mut solver = Solver::new(s.net.vae::<H, D>());
    let mut out = [[[0.0; 3]; J]; T];
    let rep = solver.solve(&s.detected, &obs, &cfg(Weights::PAPER, 10), &mut out);
    assert_eq!(rep.status, Status::Solved);
    let (before, after) = (mean_err(&s.detected, &s.truth), mean_err(&out, &s.truth));
    assert!(after < 0.3 * before, "{before} m -> {after} m ({rep:?})");
}

#[test]
fn same_input_gives_bit_identical_output() {
    let calib = Calibration::default_egowholemocap();
    let crop = CropMap::new(&calib, 4 * SIDE as u32);
    let s = setup(5);
    let maps = heatmaps(&calib, crop, &s.truth, 2.0);
    let obs = Observation::Heatmaps {
        calib: &calib,
        maps: HeatmapView::new(&maps, SIDE, crop).unwrap(),
    };
    let run = |solver: &mut Solver<SeqVae<'_, H, D>, D>| {
        let mut out = [[[0.0; 3]; J]; T];
        let rep = solver.solve(&s.detected, &obs, &Config::DEFAULT, &mut out);
        (rep, out)
    };
    let mut a = Solver::new(s.net.vae::<H, D>());
    let (ra, oa) = run(&mut a);
    // The same solver again (state left from the first run) and a fresh one.
    let (rb, ob) = run(&mut a);
    let (rc, oc) = run(&mut Solver::new(s.net.vae::<H, D>()));
    let bits = |o: &Segment| {
        o.iter()
            .flatten()
            .flatten()
            .map(|v| v.to_bits())
            .collect::<Vec<_>>()
    };
    assert_eq!(bits(&oa), bits(&ob));
    assert_eq!(bits(&oa), bits(&oc));
    assert_eq!(ra.cost_final.to_bits(), rb.cost_final.to_bits());
    assert_eq!(ra, rc);
}

#[test]
fn global_solve_maps_in_and_out_of_the_canonical_frame() {
    let s = setup(6);
    let (yaw, c0) = (2.4f32, [1.5f32, -3.0, 0.2]);
    let back = from_canonical(&to_canonical(&s.detected, yaw, c0), yaw, c0);
    assert!(mean_err(&back, &s.detected) < 1e-5);
    // A world segment that is the canonical one placed at (yaw, c0) solves to the canonical
    // solution placed the same way.
    let world = from_canonical(&s.detected, yaw, c0);
    let mut solver = Solver::new(s.net.vae::<H, D>());
    let (mut canon_out, mut world_out) = ([[[0.0; 3]; J]; T], [[[0.0; 3]; J]; T]);
    let cfg = Config::DEFAULT;
    let r1 = solver.solve(&s.detected, &Observation::None, &cfg, &mut canon_out);
    let r2 = solver.solve_global(&world, yaw, c0, &cfg, &mut world_out);
    assert_eq!((r1.status, r2.status), (Status::Solved, Status::Solved));
    let expect = from_canonical(&canon_out, yaw, c0);
    assert!(
        mean_err(&world_out, &expect) < 1e-4,
        "{}",
        mean_err(&world_out, &expect)
    );
    // Pose, acceleration and bone terms only: the solve moves towards the truth.
    assert!(mean_err(&canon_out, &s.truth) < mean_err(&s.detected, &s.truth));
    // A non-finite frame is flagged, the input comes back.
    let r = solver.solve_global(&world, f32::NAN, c0, &cfg, &mut world_out);
    assert_eq!(r.status, Status::NonFiniteInput);
    assert_eq!(world_out, world);
}

#[test]
fn no_prior_ablation_smooths_the_joints_directly() {
    // 450 unknowns: ~4.3 MB of solver state, so a thread with room for it.
    std::thread::Builder::new()
        .stack_size(64 << 20)
        .spawn(|| {
            let s = setup(7);
            let mut solver = Box::new(Solver::new(NoPrior));
            let mut out = [[[0.0; 3]; J]; T];
            let w = Weights {
                accel: 1.0,
                ..Weights::PAPER
            };
            let rep = solver.solve(&s.detected, &Observation::None, &cfg(w, 3), &mut out);
            assert_eq!(rep.status, Status::Solved);
            // Encoder = identity: the start is the detection itself (cost 0 of E_J).
            let accel = |seg: &Segment| {
                let mut a = 0.0;
                for t in 2..T {
                    for j in 0..J {
                        a += (Vec3::from(seg[t][j]) - 2.0 * Vec3::from(seg[t - 1][j])
                            + Vec3::from(seg[t - 2][j]))
                        .length();
                    }
                }
                a
            };
            assert!(accel(&out) < 0.5 * accel(&s.detected), "{rep:?}");
            assert!(rep.cost_final < rep.cost_initial);
            assert_eq!(NO_PRIOR_DIM, T * C);
        })
        .unwrap()
        .join()
        .unwrap();
}

/// Runs `f` on a thread with room for the no-prior solver's ~4.3 MB of state.
fn with_big_stack(f: impl FnOnce() + Send + 'static) {
    std::thread::Builder::new()
        .stack_size(64 << 20)
        .spawn(f)
        .unwrap()
        .join()
        .unwrap();
}

#[test]
fn a_joint_of_low_confidence_is_held_less_to_its_detection() {
    with_big_stack(|| {
        // A still body; one joint of one frame detected 20 cm off, with confidence 0.
        let truth: Segment = [egopose::skeleton::MEAN3D_CAM; T];
        let mut detected = truth;
        let (tb, jb) = (5, 3);
        detected[tb][jb][0] += 0.2;
        let mut conf = [[1.0f32; J]; T];
        conf[tb][jb] = 0.0;
        let w = Weights {
            accel: 1.0,
            pose: 1.0,
            pose_floor: 0.0,
            ..Weights::PAPER
        };
        let mut solver = Box::new(Solver::new(NoPrior));
        let off = |out: &Segment| (Vec3::from(out[tb][jb]) - Vec3::from(truth[tb][jb])).length();
        let mut alike = [[[0.0; 3]; J]; T];
        let rep = solver.solve(&detected, &Observation::None, &cfg(w, 3), &mut alike);
        assert_eq!(rep.status, Status::Solved);
        let mut weighted = [[[0.0; 3]; J]; T];
        let rep = solver.solve_weighted(
            &detected,
            Some(&conf),
            &Observation::None,
            &cfg(w, 3),
            &mut weighted,
        );
        assert_eq!(rep.status, Status::Solved);
        // Weighed alike, the outlier keeps 8 of its 20 cm; weighted by confidence, the motion term
        // carries the joint from its neighbours.
        assert!(off(&alike) > 0.05, "{}", off(&alike));
        assert!(off(&weighted) < 0.005, "{}", off(&weighted));
        // A floor of 1 (the default) or no confidences is the plain solve, bit for bit.
        let mut floor1 = [[[0.0; 3]; J]; T];
        let w1 = Weights {
            pose_floor: 1.0,
            ..w
        };
        solver.solve_weighted(
            &detected,
            Some(&conf),
            &Observation::None,
            &cfg(w1, 3),
            &mut floor1,
        );
        let mut plain = [[[0.0; 3]; J]; T];
        solver.solve(&detected, &Observation::None, &cfg(w1, 3), &mut plain);
        assert_eq!(floor1, plain);
        // A non-finite confidence counts as 0, never as NaN in the solve.
        conf[tb][jb] = f32::NAN;
        let mut nan = [[[0.0; 3]; J]; T];
        let rep = solver.solve_weighted(
            &detected,
            Some(&conf),
            &Observation::None,
            &cfg(w, 3),
            &mut nan,
        );
        assert_eq!(rep.status, Status::Solved);
        assert_eq!(nan, weighted);
    });
}

#[test]
fn the_bone_term_holds_the_wearers_own_lengths_when_given() {
    with_big_stack(|| {
        // Detections of a body 20 % larger than the wearer, every bone alike: the segment-mean
        // bone term is satisfied by it, the wearer's lengths are not.
        let truth: Segment = [egopose::skeleton::MEAN3D_CAM; T];
        let neck = Vec3::from(truth[0][0]);
        let detected: Segment =
            truth.map(|f| f.map(|p| (neck + 1.2 * (Vec3::from(p) - neck)).to_array()));
        let w = Weights {
            bone: 100.0,
            ..Weights::PAPER
        };
        let lengths = egopose::skeleton::MEAN3D_BONE_LENGTHS;
        let worst = |seg: &Segment| {
            let mut m = 0.0f32;
            for f in seg {
                for (b, &(p, c)) in egopose::skeleton::BONES.iter().enumerate() {
                    let l = (Vec3::from(f[c]) - Vec3::from(f[p])).length();
                    m = m.max((l / lengths[b] - 1.0).abs());
                }
            }
            m
        };
        let mut solver = Box::new(Solver::new(NoPrior));
        let mut mean_held = [[[0.0; 3]; J]; T];
        solver.solve(&detected, &Observation::None, &cfg(w, 40), &mut mean_held);
        let own = Config {
            bone_lengths: Some(lengths),
            ..cfg(w, 40)
        };
        let mut own_held = [[[0.0; 3]; J]; T];
        let rep = solver.solve(&detected, &Observation::None, &own, &mut own_held);
        assert_eq!(rep.status, Status::Solved);
        assert!(rep.cost_final < rep.cost_initial);
        assert!(worst(&mean_held) > 0.19, "{}", worst(&mean_held));
        assert!(worst(&own_held) < 0.01, "{} {rep:?}", worst(&own_held));
    });
}

#[test]
fn bad_inputs_are_flagged_and_return_the_initial_estimate() {
    let calib = Calibration::default_egowholemocap();
    let crop = CropMap::new(&calib, 4 * SIDE as u32);
    let s = setup(8);
    let mut solver = Solver::new(s.net.vae::<H, D>());
    let mut out = [[[9.0; 3]; J]; T];
    let good = heatmaps(&calib, crop, &s.truth, 1.5);
    let obs_good = Observation::Heatmaps {
        calib: &calib,
        maps: HeatmapView::new(&good, SIDE, crop).unwrap(),
    };

    // NaN joint.
    let mut nan = s.detected;
    nan[3][7][1] = f32::NAN;
    let r = solver.solve(&nan, &obs_good, &Config::DEFAULT, &mut out);
    assert_eq!(r.status, Status::NonFiniteInput);
    assert_eq!(out[0], nan[0]);
    assert!(out[3][7][1].is_nan() && out[3][7][0] == nan[3][7][0]);

    // Infinite joint.
    let mut inf = s.detected;
    inf[9][14][2] = f32::INFINITY;
    assert_eq!(
        solver
            .solve(&inf, &obs_good, &Config::DEFAULT, &mut out)
            .status,
        Status::NonFiniteInput
    );

    // Degenerate: one frame collapsed to a point (all zero), and all frames at one point.
    let mut collapsed = s.detected;
    collapsed[5] = [[0.0; 3]; J];
    let r = solver.solve(&collapsed, &obs_good, &Config::DEFAULT, &mut out);
    assert_eq!(r.status, Status::DegenerateSegment);
    assert_eq!(out, collapsed);
    let point = [[[0.1, 0.2, 0.3]; J]; T];
    assert_eq!(
        solver
            .solve(&point, &obs_good, &Config::DEFAULT, &mut out)
            .status,
        Status::DegenerateSegment
    );

    // All heatmaps empty.
    let zeros = vec![0.0f32; T * J * SIDE * SIDE];
    let obs0 = Observation::Heatmaps {
        calib: &calib,
        maps: HeatmapView::new(&zeros, SIDE, crop).unwrap(),
    };
    let r = solver.solve(&s.detected, &obs0, &Config::DEFAULT, &mut out);
    assert_eq!(r.status, Status::EmptyHeatmaps);
    assert_eq!(out, s.detected);

    // Wrong heatmap size is refused before any solve.
    assert_eq!(
        HeatmapView::new(&zeros[1..], SIDE, crop).unwrap_err(),
        HeatmapError::BadLength {
            found: T * J * SIDE * SIDE - 1,
            expected: T * J * SIDE * SIDE
        }
    );
    assert!(HeatmapView::new(&[], 0, crop).is_err());

    // NaN cells inside the heatmaps: sampled as 0, counted, output finite.
    let mut poisoned = good.clone();
    for v in poisoned.iter_mut().step_by(3) {
        *v = f32::NAN;
    }
    let obsn = Observation::Heatmaps {
        calib: &calib,
        maps: HeatmapView::new(&poisoned, SIDE, crop).unwrap(),
    };
    let r = solver.solve(&s.detected, &obsn, &Config::DEFAULT, &mut out);
    assert_eq!(r.status, Status::Solved);
    assert!(r.bad_samples > 0);
    assert!(out.iter().flatten().flatten().all(|v| v.is_finite()));

    // Joints behind the camera (no projection): a constant residual, still finite.
    let behind = s.detected.map(|f| f.map(|p| [p[0], p[1], -p[2]]));
    let r = solver.solve(&behind, &obs_good, &Config::DEFAULT, &mut out);
    assert_eq!(r.status, Status::Solved);
    assert!(out.iter().flatten().flatten().all(|v| v.is_finite()));
}

/// A prior whose decoder works but whose Jacobian is NaN (every factorisation fails), or whose
/// decoder itself returns NaN.
struct Broken<'a> {
    inner: SeqVae<'a, H, D>,
    nan_value: bool,
}

impl Prior<D> for Broken<'_> {
    type Scratch = Scratch<H, D>;
    fn new_scratch(&self) -> Self::Scratch {
        Scratch::new()
    }
    fn encode(&self, seg: &Segment, s: &mut Self::Scratch) -> [f32; D] {
        self.inner.encode(seg, s)
    }
    fn decode(&self, z: &[f32; D], s: &mut Self::Scratch, out: &mut Segment) {
        self.inner.decode(z, s, out);
        if self.nan_value {
            out[0][0][0] = f32::NAN;
        }
    }
    fn decode_with_jacobian(
        &self,
        z: &[f32; D],
        s: &mut Self::Scratch,
        out: &mut Segment,
        jac: &mut SegmentJacobian<D>,
    ) {
        self.decode(z, s, out);
        *jac = [[[f32::NAN; D]; C]; T];
    }
}

#[test]
fn failed_factorisations_raise_damping_then_keep_the_iterate() {
    let s = setup(9);
    let cfg = Config {
        max_damping_retries: 3,
        ..Config::DEFAULT
    };
    let mut solver = Solver::new(Broken {
        inner: s.net.vae(),
        nan_value: false,
    });
    let mut out = [[[0.0; 3]; J]; T];
    let r = solver.solve(&s.detected, &Observation::None, &cfg, &mut out);
    assert_eq!(r.status, Status::Solved);
    assert_eq!((r.factor_failures, r.accepted), (4, 0));
    // The kept iterate is the decoded encoder mean.
    let vae: SeqVae<'_, H, D> = s.net.vae();
    let mut sc = Scratch::new();
    let mut expect = [[[0.0; 3]; J]; T];
    vae.decode(&vae.encode(&s.detected, &mut sc), &mut sc, &mut expect);
    assert_eq!(out, expect);

    let mut solver = Solver::new(Broken {
        inner: s.net.vae(),
        nan_value: true,
    });
    let r = solver.solve(&s.detected, &Observation::None, &cfg, &mut out);
    assert_eq!(r.status, Status::NumericalFailure);
    assert_eq!(out, s.detected);
}

/// A prior that holds one pose for the whole segment: `z` is that pose, the encoder mean the
/// segment's mean pose. Its decoded encoder mean is pulled a tenth of the way to a joint that
/// is wrong in one frame, so that joint stands out from the rest by its distance to it.
struct Still;

impl Prior<C> for Still {
    type Scratch = ();
    fn new_scratch(&self) {}
    fn encode(&self, seg: &Segment, _: &mut ()) -> [f32; C] {
        let mut z = [0.0; C];
        for f in seg {
            for (c, v) in f.iter().flatten().enumerate() {
                z[c] += v / T as f32;
            }
        }
        z
    }
    fn decode(&self, z: &[f32; C], _: &mut (), out: &mut Segment) {
        for f in out.iter_mut() {
            for (c, v) in f.iter_mut().flatten().enumerate() {
                *v = z[c];
            }
        }
    }
    fn decode_with_jacobian(
        &self,
        z: &[f32; C],
        s: &mut (),
        out: &mut Segment,
        jac: &mut SegmentJacobian<C>,
    ) {
        self.decode(z, s, out);
        for rows in jac.iter_mut() {
            for (c, row) in rows.iter_mut().enumerate() {
                row.fill(0.0);
                row[c] = 1.0;
            }
        }
    }
}

#[test]
fn the_robust_pose_term_lets_go_of_a_gross_error() {
    // A still body, detected within 1 cm, but the right wrist 0.5 m off in one frame (a swap
    // or a spell of the detector's). Pose term only, so the solve is a weighted mean per joint.
    let mut g = Lcg(11);
    let pose: [[f32; 3]; J] = core::array::from_fn(|j| [0.1 * j as f32, -0.4, 0.8 + g.next()]);
    let mut detected = [pose; T];
    for f in detected.iter_mut() {
        for p in f.iter_mut() {
            for v in p.iter_mut() {
                *v += 0.01 * g.next();
            }
        }
    }
    let wrist = 3;
    detected[6][wrist][0] += 0.5;
    let err = |out: &Segment| (Vec3::from(out[0][wrist]) - Vec3::from(pose[wrist])).length();
    let solve = |robust: f32| {
        let w = Weights {
            pose: 1.0,
            accel: 0.0,
            bone: 0.0,
            pose_robust: robust,
            ..Weights::PAPER
        };
        let mut out = [[[0.0; 3]; J]; T];
        let mut solver = Box::new(Solver::new(Still));
        let rep = solver.solve(&detected, &Observation::None, &cfg(w, 3), &mut out);
        assert_eq!(rep.status, Status::Solved, "{rep:?}");
        out
    };
    let (plain, robust) = (solve(0.0), solve(0.1));
    println!(
        "wrist error: plain {} m, robust {} m",
        err(&plain),
        err(&robust)
    );
    // Least squares moves the wrist by a tenth of the error; the Cauchy weight (0.45 m from
    // the start against 0.05 m for the frames that agree) keeps it within a centimetre.
    assert!(err(&plain) > 0.04, "plain: {} m", err(&plain));
    assert!(err(&robust) < 0.01, "robust: {} m", err(&robust));
    // Joints that agree with each other are held as before.
    for j in (0..J).filter(|&j| j != wrist) {
        let d = (Vec3::from(plain[0][j]) - Vec3::from(robust[0][j])).length();
        assert!(d < 2e-3, "joint {j} moved {d} m");
    }
}
