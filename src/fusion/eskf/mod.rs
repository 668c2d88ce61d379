//! The filter's machinery, one file per concern as PX4 EKF2 keeps one per aiding source: the
//! state, its types and the filter's memory here; [`propagate`] (IMU), [`vo_update`] (the VO
//! aiding source and map anchoring), [`align`] (a new map's visual-inertial alignment) and
//! [`history`] (health and the output history). See the parent module's doc for the model.

mod align;
mod history;
mod propagate;
mod vo_update;
use super::{FusionConfig, FusionCounters, FusionHealth};
use crate::hal::{ImuSample, VoPose};
use nalgebra::{Matrix3, Quaternion, SMatrix, UnitQuaternion, Vector3};

/// IMU samples (and camera estimates) kept: 2.56 s at 400 Hz.
pub const IMU_HISTORY: usize = 1024;
/// VO poses that may wait for the IMU to catch up (a pose whose image time is newer than the
/// newest IMU sample).
pub const VO_PENDING: usize = 4;

/// VO poses of a new map kept for its visual-inertial alignment (1.28 s at 25 Hz).
pub const ALIGN_MAX: usize = 32;

/// VO poses whose normalised innovation squares (NIS) are averaged for the consistency check
/// (0.4 s at 25 Hz).
pub const NIS_WINDOW: usize = 10;

/// Error-state dimension.
const N: usize = 22;
const IP: usize = 0;
const IV: usize = 3;
const ITH: usize = 6;
const IBG: usize = 9;
const IBA: usize = 12;
const IMT: usize = 15;
const IMP: usize = 18;
const IMS: usize = 21;

type V3 = Vector3<f64>;
type M3 = Matrix3<f64>;
type Uq = UnitQuaternion<f64>;
type Cov = SMatrix<f64, N, N>;

/// The largest plausible |specific force|, m/s^2 (32 g) and |rate|, rad/s.
const MAX_ACCEL_M_S2: f32 = 32.0 * 9.81;
const MAX_GYRO_RAD_S: f32 = 40.0;

fn v3(a: [f32; 3]) -> V3 {
    V3::new(a[0] as f64, a[1] as f64, a[2] as f64)
}

fn uq_xyzw(q: [f64; 4]) -> Uq {
    Uq::from_quaternion(Quaternion::new(q[3], q[0], q[1], q[2]))
}

fn skew(v: &V3) -> M3 {
    v.cross_matrix()
}

fn rot(q: &Uq) -> M3 {
    q.to_rotation_matrix().into_inner()
}

fn set3(p: &mut Cov, r: usize, c: usize, m: &M3) {
    p.fixed_view_mut::<3, 3>(r, c).copy_from(m);
}

/// The current VO map in the world: `p_world = s R_world_map p_map + p_world_map`.
#[derive(Clone, Copy, Debug)]
struct Map {
    id: u32,
    q_wm: Uq,
    p_wm: V3,
    /// Metres per map unit (linear: the position residual is then linear in it).
    s: f64,
    rejections: u32,
    /// The first pose of the current run of rejections, and the filter's camera pose then.
    streak: Option<(VoPose, V3, Uq)>,
    /// The last pose received in this map (used or not).
    prev: Option<VoPose>,
}

/// The normalised innovation squares of the last [`NIS_WINDOW`] poses (used or rejected).
#[derive(Clone, Copy, Debug)]
struct NisWindow {
    vals: [f32; NIS_WINDOW],
    len: u8,
    next: u8,
}

impl NisWindow {
    const EMPTY: NisWindow = NisWindow {
        vals: [0.0; NIS_WINDOW],
        len: 0,
        next: 0,
    };

    fn push(&mut self, x: f64) {
        self.vals[self.next as usize] = x as f32;
        self.next = ((self.next as usize + 1) % NIS_WINDOW) as u8;
        self.len = (self.len + 1).min(NIS_WINDOW as u8);
    }

    /// The mean once the window is full.
    fn full_mean(&self) -> Option<f64> {
        (self.len as usize == NIS_WINDOW)
            .then(|| self.vals.iter().map(|&x| x as f64).sum::<f64>() / NIS_WINDOW as f64)
    }
}

/// A filter state at one time: nominal, covariance, and where it is in the IMU stream.
#[derive(Clone, Copy, Debug)]
struct State {
    t_ns: i64,
    p: V3,
    v: V3,
    q: Uq,
    bg: V3,
    ba: V3,
    map: Option<Map>,
    cov: Cov,
    /// The (raw) IMU reading at `t_ns`, the start of the next trapezoid.
    w_raw: V3,
    a_raw: V3,
    /// The next IMU sample (ring sequence number) to consume.
    next_seq: u64,
    /// Image time of the last VO pose used (or anchored).
    last_vo_ns: Option<i64>,
    /// The IMU says the navigation states are wrong since the last VO pose: a step longer than
    /// [`FusionConfig::imu_reset_gap_s`] or a reading at its rail. The next VO pose resets them.
    imu_fault: bool,
    /// VO poses used in a row since the last reset, coast or inconsistency: `Tracking` is
    /// earned with [`FusionConfig::recover_poses`] of them (hysteresis).
    earned: u32,
    /// The consistency check's window.
    nis: NisWindow,
}

impl State {
    fn finite(&self) -> bool {
        let map_ok = self.map.is_none_or(|m| {
            m.p_wm.iter().all(|x| x.is_finite())
                && m.q_wm.coords.iter().all(|x| x.is_finite())
                && m.s.is_finite()
        });
        self.p.iter().all(|x| x.is_finite())
            && self.v.iter().all(|x| x.is_finite())
            && self.q.coords.iter().all(|x| x.is_finite())
            && self.bg.iter().all(|x| x.is_finite())
            && self.ba.iter().all(|x| x.is_finite())
            && self.cov.iter().all(|x| x.is_finite())
            && map_ok
    }
}

/// A new map's first poses and the filter just before it was anchored, for the one-off
/// visual-inertial alignment of that map (parent module doc, "Aligning a new map").
#[derive(Clone, Debug)]
struct Align {
    /// The filter at the map's first pose, before anchoring (`None`: nothing to align).
    snap: Option<State>,
    /// The map's poses so far, the first one included.
    poses: heapless::Vec<VoPose, ALIGN_MAX>,
}

/// The alignment's answer: scale, velocity and acceleration corrections, the scale's relative
/// standard deviation.
struct AlignFit {
    s: f64,
    dv: V3,
    da: V3,
    rel_sigma: f64,
}

/// One recorded camera estimate (at an IMU sample).
#[derive(Clone, Copy, Debug)]
struct Entry {
    t_ns: i64,
    p: [f32; 3],
    q: [f32; 4],
    scale: f32,
    cov_p: [f32; 3],
    cov_th: [f32; 3],
    health: FusionHealth,
    map_id: Option<u32>,
    /// World velocity, m/s, and world angular rate, rad/s (for extrapolation).
    v: [f32; 3],
    w: [f32; 3],
}

const ENTRY_ZERO: Entry = Entry {
    t_ns: 0,
    p: [0.0; 3],
    q: [0.0, 0.0, 0.0, 1.0],
    scale: 1.0,
    cov_p: [0.0; 3],
    cov_th: [0.0; 3],
    health: FusionHealth::Initialising,
    map_id: None,
    v: [0.0; 3],
    w: [0.0; 3],
};

const IMU_ZERO: ImuSample = ImuSample {
    t_ns: 0,
    gyro_rad_s: [0.0; 3],
    accel_m_s2: [0.0; 3],
};

/// The whole filter (see the parent module).
#[derive(Clone)]
pub(super) struct Core {
    cfg: FusionConfig,
    /// `T_imu_cam`.
    q_ic: Uq,
    r_ic: M3,
    p_ic: V3,
    imu: [ImuSample; IMU_HISTORY],
    /// Per ring sample: the interval ending at it was not measured (a long gap before it, or
    /// a reading at the rail).
    unmeasured: [bool; IMU_HISTORY],
    /// Accepted IMU samples so far (= sequence number of the next one).
    n_imu: u64,
    last_imu_ns: Option<i64>,
    /// Sum of the start-up accelerometer samples, each rotated by the gyro into the frame of
    /// the first one, and that rotation (first sample's frame <- current sample's frame).
    init_sum_a: V3,
    init_q: Uq,
    init_count: u32,
    /// Sequence number of the first estimate (`None`: not initialised).
    init_seq: Option<u64>,
    /// The filter at the last VO image time.
    filt: State,
    /// The filter propagated to the newest IMU sample.
    front: State,
    out: [Entry; IMU_HISTORY],
    pending: heapless::Deque<VoPose, VO_PENDING>,
    align: Align,
    pub(super) counters: FusionCounters,
}

fn empty_state() -> State {
    State {
        t_ns: 0,
        p: V3::zeros(),
        v: V3::zeros(),
        q: Uq::identity(),
        bg: V3::zeros(),
        ba: V3::zeros(),
        map: None,
        cov: Cov::zeros(),
        w_raw: V3::zeros(),
        a_raw: V3::zeros(),
        next_seq: 0,
        last_vo_ns: None,
        imu_fault: false,
        earned: 0,
        nis: NisWindow::EMPTY,
    }
}

impl Core {
    pub(super) fn new(cfg: &FusionConfig) -> Core {
        let q_ci = uq_xyzw(cfg.q_cam_imu);
        let p_ci = V3::new(cfg.p_cam_imu[0], cfg.p_cam_imu[1], cfg.p_cam_imu[2]);
        // T_imu_cam = T_cam_imu^-1.
        let q_ic = q_ci.inverse();
        let p_ic = -(q_ic * p_ci);
        Core {
            cfg: *cfg,
            q_ic,
            r_ic: rot(&q_ic),
            p_ic,
            imu: [IMU_ZERO; IMU_HISTORY],
            unmeasured: [false; IMU_HISTORY],
            n_imu: 0,
            last_imu_ns: None,
            init_sum_a: V3::zeros(),
            init_q: Uq::identity(),
            init_count: 0,
            init_seq: None,
            filt: empty_state(),
            front: empty_state(),
            out: [ENTRY_ZERO; IMU_HISTORY],
            pending: heapless::Deque::new(),
            align: Align {
                snap: None,
                poses: heapless::Vec::new(),
            },
            counters: FusionCounters::default(),
        }
    }

    pub(super) fn is_initialised(&self) -> bool {
        self.init_seq.is_some()
    }

    pub(super) fn newest_imu_ns(&self) -> Option<i64> {
        self.last_imu_ns
    }

    pub(super) fn biases(&self) -> Option<([f64; 3], [f64; 3])> {
        self.init_seq?;
        let f = &self.front;
        Some((f.bg.into(), f.ba.into()))
    }

    pub(super) fn gravity_in_imu(&self) -> Option<[f64; 3]> {
        self.init_seq?;
        Some((self.front.q.inverse() * V3::new(0.0, 0.0, -1.0)).into())
    }

    fn sample(&self, seq: u64) -> &ImuSample {
        &self.imu[(seq % IMU_HISTORY as u64) as usize]
    }

    /// Restarts from scratch (keeps the counters): after a non-finite state.
    fn restart(&mut self) {
        let counters = self.counters;
        *self = Core::new(&self.cfg);
        self.counters = counters;
        self.counters.filter_resets += 1;
    }
}

fn symmetrise(p: &Cov) -> Cov {
    (p + p.transpose()) * 0.5
}
