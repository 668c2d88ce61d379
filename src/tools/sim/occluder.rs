//! Desks: room objects between the wearer's head and legs (issue 18, item 5).
//!
//! On the real egocentric frames the legs are often out of sight under a desk or a counter,
//! and a model that never saw that draws them on the furniture at ordinary confidence. The
//! rendered rooms stand their boxes along the walls ([`super::scene::Room`]), so no frame of
//! the plain dataset has a joint hidden by a room object (visibility code 3). `render dataset
//! --desks F` gives a share `F` of the frames a desk in front of the wearer:
//!
//! - **Where.** A horizontal slab, 2.5-6 cm thick, whose top is between just above the higher
//!   knee and 10 cm above the hips (a desk for a seated body, where knees and hips are level; a
//!   desk or a counter for a standing one), and at least [`HEAD_CLEARANCE_M`] below the camera.
//!   Its near edge is from 15 cm behind to 15 cm in front of the hips' centre, along the
//!   body's facing direction (the hip line turned about world up), and it reaches 0.7-1.4 m
//!   across and forward. A desk hides the legs from the head only where its edge is about as
//!   close as the belly: the feet are nearly below the eyes, so a near edge 30 cm ahead hid
//!   at most a toe (`scripts/desk_sheet.py` on the first draft).
//! - **Why per frame.** The dataset's frames are independent samples of the still images the
//!   local model sees, so the desk is placed for each frame's body, as the rooms are drawn per
//!   clip. A limb that reaches into the slab is cut by it, which from the head looks like a
//!   limb that goes under the desk's edge. Simulated sessions (`egopose sim`) have no desks:
//!   their rooms are static, and a desk that followed the wearer would give the VO a moving
//!   scene.
//! - **Axis-aligned.** Room objects are world-axis boxes ([`RoomBox`]), so the slab is a
//!   square centred along the facing direction; for a wearer facing diagonally its near corner
//!   is up to 0.3 of its half-width closer than the near edge.
//! - **Labels.** The renderer labels a joint behind the slab [`super::render::Visibility::
//!   OccludedByScene`] (code 3) with the same ray test as any room box.
//! - **Randomness.** Every draw comes from the ChaCha stream `(seed, shard clip id, frame,
//!   Stream::Occluder)`, so a shard is the same on every run and any number of threads.
use super::scene::RoomBox;
use super::{Stream, rng};
use crate::skeleton::{Joint, NUM_JOINTS};
use glam::Vec3;
use rand::RngExt;

/// The desk's top stays at least this far below the camera, metres.
pub const HEAD_CLEARANCE_M: f32 = 0.25;

/// The desk of one frame, or `None` for a frame without one (probability `1 − fraction`) or a
/// body whose facing direction is undefined (hips on one vertical line). `joints_world` are
/// the frame's 15 joints (world, z up, metres), `camera_z` the camera's height.
pub fn desk(
    joints_world: &[[f32; 3]; NUM_JOINTS],
    camera_z: f32,
    seed: u64,
    clip_id: u64,
    frame: u64,
    fraction: f32,
) -> Option<RoomBox> {
    let mut r = rng(seed, clip_id, frame, Stream::Occluder);
    if fraction.is_nan() || r.random::<f32>() >= fraction {
        return None;
    }
    let j = |k: Joint| Vec3::from(joints_world[k as usize]);
    let (rh, lh) = (j(Joint::RHip), j(Joint::LHip));
    let hips = (rh + lh) * 0.5;
    // Facing: the hip line (right to left) turned about world up (a body facing +y has its
    // left hip at -x).
    let across = Vec3::new(lh.x - rh.x, lh.y - rh.y, 0.0);
    let forward = across.cross(Vec3::Z).try_normalize()?;
    let knee_z = j(Joint::RKnee).z.max(j(Joint::LKnee).z);
    let mut u = |a: f32, b: f32| r.random_range(a..b);
    let lo = knee_z + 0.04;
    let hi = (hips.z + 0.10).max(lo + 0.05);
    let top = u(lo, hi).min(camera_z - HEAD_CLEARANCE_M);
    let thick = u(0.025, 0.06);
    let near = u(-0.15, 0.15);
    let half = u(0.35, 0.7);
    let albedo = u(0.05, 0.7);
    let c = hips + forward * (near + half);
    Some(RoomBox {
        min: Vec3::new(c.x - half, c.y - half, top - thick),
        max: Vec3::new(c.x + half, c.y + half, top),
        albedo,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A body standing at the origin facing +y (left hip at −x, toes at +y).
    fn standing() -> [[f32; 3]; NUM_JOINTS] {
        let mut p = [[0.0f32; 3]; NUM_JOINTS];
        let set = |p: &mut [[f32; 3]; NUM_JOINTS], k: Joint, v: [f32; 3]| p[k as usize] = v;
        set(&mut p, Joint::Neck, [0.0, 0.0, 1.45]);
        set(&mut p, Joint::RShoulder, [0.18, 0.0, 1.4]);
        set(&mut p, Joint::LShoulder, [-0.18, 0.0, 1.4]);
        set(&mut p, Joint::RHip, [0.1, 0.0, 0.95]);
        set(&mut p, Joint::LHip, [-0.1, 0.0, 0.95]);
        set(&mut p, Joint::RKnee, [0.1, 0.02, 0.5]);
        set(&mut p, Joint::LKnee, [-0.1, 0.02, 0.5]);
        set(&mut p, Joint::RAnkle, [0.1, 0.0, 0.08]);
        set(&mut p, Joint::LAnkle, [-0.1, 0.0, 0.08]);
        set(&mut p, Joint::RToe, [0.1, 0.15, 0.02]);
        set(&mut p, Joint::LToe, [-0.1, 0.15, 0.02]);
        p
    }

    #[test]
    fn a_desk_stands_in_front_between_knees_and_head() {
        let p = standing();
        let mut n = 0;
        for f in 0..400 {
            let Some(d) = desk(&p, 1.6, 3, 9, f, 0.5) else {
                continue;
            };
            n += 1;
            // In front (the toes' side): the near edge within 15 cm of the hips' centre.
            assert!(d.min.y >= -0.15 - 1e-4 && d.min.y <= 0.15 + 1e-4, "{d:?}");
            assert!(d.max.y > 0.55, "{d:?}");
            assert!(d.min.x < 0.0 && d.max.x > 0.0, "{d:?}");
            // Top above the knees, below hips + 10 cm and the camera's clearance.
            assert!(d.max.z > 0.54 - 1e-4 && d.max.z <= 1.05 + 1e-4, "{d:?}");
            assert!(d.max.z <= 1.6 - HEAD_CLEARANCE_M + 1e-4);
            let t = d.max.z - d.min.z;
            assert!((0.025..=0.06).contains(&t), "{t}");
        }
        // About half the frames, and the same draws every time.
        assert!((160..240).contains(&n), "{n}");
        assert_eq!(desk(&p, 1.6, 3, 9, 7, 0.5), desk(&p, 1.6, 3, 9, 7, 0.5));
        assert!(desk(&p, 1.6, 3, 9, 7, 0.0).is_none());
        assert!((0..50).all(|f| desk(&p, 1.6, 3, 9, f, f32::NAN).is_none()));
    }

    #[test]
    fn a_turned_body_turns_its_desk() {
        // The same body turned 90 degrees about z (facing -x): the desk moves to -x.
        let p = standing().map(|[x, y, z]| [-y, x, z]);
        let d = (0..50)
            .find_map(|f| desk(&p, 1.6, 1, 2, f, 1.0))
            .expect("fraction 1 gives a desk");
        assert!(d.max.x <= 0.15 + 1e-4 && d.min.x < -0.55, "{d:?}");
    }

    #[test]
    fn a_low_camera_keeps_its_clearance() {
        // A crouch: the camera 0.9 m high, knees at 0.5.
        let p = standing();
        for f in 0..100 {
            if let Some(d) = desk(&p, 0.9, 5, 5, f, 1.0) {
                assert!(d.max.z <= 0.9 - HEAD_CLEARANCE_M + 1e-4, "{d:?}");
            }
        }
    }
}
