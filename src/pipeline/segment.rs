//! The segment solve, one function per stage (module doc of [`super`], step 4):
//!
//! 1. [`fill_missing`]: each joint a frame did not detect is carried from the nearest frame
//!    that has it (the standard pose when none has);
//! 2. the camera at every slot's time, asked of the tracker at solve time;
//! 3. the local solve over the local VAE (heatmap reprojection, pose, acceleration, bone);
//! 4. [`lift`]: to the world with each frame's camera;
//! 5. the +Smooth row's Gaussian ([`super::smooth`]);
//! 6. [`plausible_camera_path`]: whether the segment's camera moves as a head can;
//! 7. the global solve over the global VAE, in the canonical frame of the segment's first camera;
//! 8. emission of the frames not yet emitted, each with its status.
//!
//! Every stage is fixed-size work on `[_; B]` arrays; nothing allocates.

use super::{
    B, CameraFix, CameraHealth, CameraTracker, MAX_CAMERA_SPEED, Pipeline, PoseOutput, Slot,
    SlotKind, Variant, smooth,
};
use crate::hal::{InvalidReason, PoseRecord, TrackStatus};
use crate::local::{HEATMAP_SIDE, J, LocalModel};
use crate::prior::{self, Segment};
use crate::skeleton::MEAN3D_CAM;
use crate::solve::{self, Observation, Status};
use glam::{DQuat, DVec3, Quat, Vec3};

/// The index nearest to `t` in `0..n` for which `ok` holds (earlier first on ties).
pub fn nearest(n: usize, t: usize, ok: impl Fn(usize) -> bool) -> Option<usize> {
    (0..n).find_map(|d| {
        if t >= d && ok(t - d) {
            Some(t - d)
        } else if t + d < n && ok(t + d) {
            Some(t + d)
        } else {
            None
        }
    })
}

/// Stage 1: the segment's detections with every missing joint filled. Joint `j` of frame `t`
/// is `detected[t][j]` where `has(t, j)`; otherwise it is taken from the nearest frame that has
/// it (earlier first on ties), or from the standard pose ([`MEAN3D_CAM`]) when no frame of the
/// segment has it. The flag says whether any frame had any joint.
pub fn fill_missing(detected: &Segment, has: impl Fn(usize, usize) -> bool) -> (Segment, bool) {
    let mut any = false;
    let mut det: Segment = [[[0.0; 3]; J]; B];
    for j in 0..J {
        for t in 0..B {
            det[t][j] = match nearest(B, t, |s| has(s, j)) {
                Some(s) => {
                    any = true;
                    detected[s][j]
                }
                None => MEAN3D_CAM[j],
            };
        }
    }
    (det, any)
}

/// Stage 4: camera-frame joints to the world, `P_world = R_world_cam · P_cam + p_world_cam`,
/// with frame `t`'s camera `cam_of(t)`.
pub fn lift(local: &Segment, cam_of: impl Fn(usize) -> CameraFix) -> Segment {
    let mut world: Segment = [[[0.0; 3]; J]; B];
    for t in 0..B {
        let c = cam_of(t);
        let r = Quat::from_array(c.q_world_cam).normalize();
        let p = Vec3::from(c.p_world_cam);
        for j in 0..J {
            world[t][j] = (r * Vec3::from(local[t][j]) + p).to_array();
        }
    }
    world
}

/// Stage 6: whether the camera moves at most [`MAX_CAMERA_SPEED`] between consecutive slots
/// (`slot_t_ns`), a step of several frame periods (`period_ns`) allowing as many times the
/// distance. A fused camera that moves faster has diverged.
pub fn plausible_camera_path(
    slot_t_ns: &[i64; B],
    cam_of: impl Fn(usize) -> Option<CameraFix>,
    period_ns: i64,
) -> bool {
    let dt_s = (period_ns.max(1) as f32) * 1e-9;
    (1..B).all(|t| match (cam_of(t - 1), cam_of(t)) {
        (Some(a), Some(b)) => {
            let step = (Vec3::from(b.p_world_cam) - Vec3::from(a.p_world_cam)).length();
            let frames =
                libm::roundf((slot_t_ns[t] - slot_t_ns[t - 1]) as f32 * 1e-9 / dt_s).max(1.0);
            step <= MAX_CAMERA_SPEED * dt_s * frames
        }
        _ => true,
    })
}

fn camera_finite(c: &CameraFix) -> bool {
    c.p_world_cam
        .iter()
        .chain(&c.q_world_cam)
        .all(|v| v.is_finite())
        && Quat::from_array(c.q_world_cam).length_squared() > 1e-6
}

impl<M: LocalModel, C: CameraTracker> Pipeline<'_, M, C> {
    /// Solves the full ring `slots[0..B]` and emits the slots not yet emitted.
    pub(super) fn solve_segment(&mut self, now_ns: i64, out: &mut PoseOutput) {
        self.counters.segments += 1;
        let slots = self.slots;
        // 1. Detections.
        let detected: Segment = core::array::from_fn(|t| slots[t].detected);
        let (det, any) = fill_missing(&detected, |t, j| {
            matches!(slots[t].kind, SlotKind::Frame | SlotKind::Pad)
                && Vec3::from(slots[t].detected[j]).is_finite()
        });
        // 2. Cameras at every slot's time, missing ones from the nearest that has one.
        let own_cam = self.cameras(&slots);
        let cam_of = |t: usize| nearest(B, t, |s| own_cam[s].is_some()).and_then(|s| own_cam[s]);
        let have_camera = own_cam.iter().any(Option::is_some);
        let mut flagged = false;
        let mut world: Segment = [[[0.0; 3]; J]; B];
        if any && have_camera {
            // 3. Local solve.
            let mut local = det;
            if self.cfg.variant.local() {
                let conf: [[f32; J]; B] = core::array::from_fn(|t| {
                    let (c, v) = (slots[t].confidence, slots[t].visibility);
                    if self.cfg.pose_weights_from_visibility {
                        core::array::from_fn(|j| if c[j] > 0.0 { v[j] } else { 0.0 })
                    } else {
                        c
                    }
                });
                flagged |= self.local_solve(&det, &conf, &mut local);
            }
            // 4. To the world.
            world = lift(&local, |t| cam_of(t).expect("some slot has a camera"));
            // 5. +Smooth.
            if self.cfg.variant == Variant::Smooth {
                let src = world;
                smooth::gaussian(&src, &mut world, self.cfg.smooth_sigma_frames, |t| {
                    slots[t].kind == SlotKind::Frame
                });
            }
            // 6. Global solve, over a camera path a head can make.
            if self.cfg.variant.global() {
                let slot_t: [i64; B] = core::array::from_fn(|t| slots[t].t_ns);
                if plausible_camera_path(&slot_t, cam_of, self.period_ns) {
                    // 7.
                    let c0 = cam_of(0).expect("some slot has a camera");
                    flagged |= self.global_solve(&slots, &c0, &mut world);
                } else {
                    self.counters.global_skipped += 1;
                }
            }
        }
        // 8. Emit.
        self.emit(now_ns, &slots, &world, &own_cam, flagged, out);
    }

    /// Stage 2: the tracker's camera at each slot's time; `None` where it has none, or only a
    /// lost or non-finite one.
    fn cameras(&self, slots: &[Slot; B]) -> [Option<CameraFix>; B] {
        let mut own_cam: [Option<CameraFix>; B] = [None; B];
        for (c, s) in own_cam.iter_mut().zip(slots) {
            *c = self
                .tracker
                .camera_at(s.t_ns)
                .filter(|c| c.health != CameraHealth::Lost && camera_finite(c));
        }
        own_cam
    }

    /// Stage 3: the local solve of `det` (with its joints' confidences `conf`, 0 where a joint
    /// was filled in) into `local`; true when its result is flagged (counted in
    /// [`super::Counters::local_flagged`]).
    fn local_solve(&mut self, det: &Segment, conf: &[[f32; J]; B], local: &mut Segment) -> bool {
        let maps = solve::HeatmapView::new(&self.ring[..], HEATMAP_SIDE, self.decoder.crop_map())
            .expect("the ring holds B frames of HEATMAP_LEN");
        let obs = Observation::Heatmaps {
            calib: &self.calib,
            maps,
        };
        let rep = self
            .local
            .solve_weighted(det, Some(conf), &obs, &self.cfg.local, local);
        let flagged = rep.status != Status::Solved && rep.status != Status::EmptyHeatmaps;
        if flagged {
            self.counters.local_flagged += 1;
        }
        flagged
    }

    /// Stage 7: the global solve of `world` in the canonical frame of the segment's first camera
    /// `c0`; `world` takes the result unless it is flagged (then true is returned and counted in
    /// [`super::Counters::global_flagged`]). With [`super::Config::anchor_emitted`] the frames
    /// already emitted enter as their emitted poses.
    fn global_solve(&mut self, slots: &[Slot; B], c0: &CameraFix, world: &mut Segment) -> bool {
        let mut input = *world;
        if self.cfg.anchor_emitted {
            for (i, s) in input.iter_mut().zip(slots) {
                if let (true, Some(w)) = (s.emitted, s.emitted_world) {
                    *i = w;
                }
            }
        }
        let q0 = Quat::from_array(c0.q_world_cam).normalize();
        let (yaw0, c0w) = prior::window::global_frame(
            DQuat::from_xyzw(q0.x as f64, q0.y as f64, q0.z as f64, q0.w as f64),
            DVec3::new(
                c0.p_world_cam[0] as f64,
                c0.p_world_cam[1] as f64,
                c0.p_world_cam[2] as f64,
            ),
        );
        let c0f = [c0w.x as f32, c0w.y as f32, c0w.z as f32];
        let mut solved = input;
        let rep = self
            .global
            .solve_global(&input, yaw0 as f32, c0f, &self.cfg.global, &mut solved);
        if rep.status != Status::Solved {
            self.counters.global_flagged += 1;
            true
        } else {
            *world = solved;
            false
        }
    }

    /// Stage 8: a record for every slot not yet emitted (pads never are), in slot order.
    fn emit(
        &mut self,
        now_ns: i64,
        slots: &[Slot; B],
        world: &Segment,
        own_cam: &[Option<CameraFix>; B],
        flagged: bool,
        out: &mut PoseOutput,
    ) {
        for t in 0..B {
            let s = slots[t];
            if s.emitted {
                continue;
            }
            let reason = match s.kind {
                SlotKind::Gap => Some(InvalidReason::SequenceGap),
                SlotKind::BadFrame => Some(InvalidReason::BadFrame),
                SlotKind::ModelFailure => Some(InvalidReason::ModelFailure),
                SlotKind::NoImage => Some(InvalidReason::NoImage),
                SlotKind::Pad => continue,
                SlotKind::Frame if own_cam[t].is_none() => Some(InvalidReason::NoCameraPose),
                SlotKind::Frame if flagged => Some(InvalidReason::SolverRejected),
                SlotKind::Frame => None,
            };
            let camera = own_cam[t].map(|c| c.pose());
            let record = match reason {
                Some(r) => self.invalid_record(s.seq, s.t_ns, r, camera),
                None => {
                    let cam = own_cam[t].expect("checked above");
                    let coasting = cam.health == CameraHealth::Coasting;
                    let mut conf = s.confidence;
                    if coasting {
                        conf.iter_mut().for_each(|c| *c *= 0.5);
                    }
                    self.last_valid = Some(world[t]);
                    self.slots[t].emitted_world = Some(world[t]);
                    PoseRecord {
                        seq: s.seq,
                        t_ns: s.t_ns,
                        status: if coasting {
                            TrackStatus::Coasting
                        } else {
                            TrackStatus::Tracked
                        },
                        joints_world: world[t],
                        confidence: conf,
                        visibility: s.visibility,
                        camera,
                    }
                }
            };
            self.slots[t].emitted = true;
            self.push_out(now_ns, record, out);
        }
    }
}
