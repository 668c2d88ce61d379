//! The filter's machinery: state, propagation, VO update, map anchoring, the rings. See the
//! parent module's doc for the model.
use super::{CameraEstimate, FusionConfig, FusionCounters, FusionHealth};
use crate::hal::{ImuSample, VoPose, VoState};
use nalgebra::{Matrix3, Quaternion, Rotation3, SMatrix, SVector, UnitQuaternion, Vector3};

/// IMU samples (and camera estimates) kept: 2.56 s at 400 Hz.
pub const IMU_HISTORY: usize = 1024;
/// VO poses that may wait for the IMU to catch up (a pose whose image time is newer than the
/// newest IMU sample).
pub const VO_PENDING: usize = 4;

/// VO poses of a new map kept for its visual-inertial alignment (1.28 s at 25 Hz).
pub const ALIGN_MAX: usize = 32;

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

    pub(super) fn push_imu(&mut self, s: &ImuSample) {
        let vals = s.gyro_rad_s.iter().chain(s.accel_m_s2.iter());
        if vals.clone().any(|x| !x.is_finite()) {
            self.counters.imu_non_finite += 1;
            return;
        }
        if s.gyro_rad_s.iter().any(|x| x.abs() > MAX_GYRO_RAD_S)
            || s.accel_m_s2.iter().any(|x| x.abs() > MAX_ACCEL_M_S2)
        {
            self.counters.imu_out_of_range += 1;
            return;
        }
        if let Some(last) = self.last_imu_ns {
            if s.t_ns <= last {
                self.counters.imu_out_of_order += 1;
                return;
            }
            let dt_s = (s.t_ns - last) as f64 * 1e-9;
            if dt_s * self.cfg.imu_rate_hz > self.cfg.imu_gap_periods {
                self.counters.imu_gaps += 1;
            }
        }
        let seq = self.n_imu;
        self.imu[(seq % IMU_HISTORY as u64) as usize] = *s;
        self.n_imu += 1;
        self.last_imu_ns = Some(s.t_ns);
        self.counters.imu_samples += 1;

        if self.init_seq.is_none() {
            if self.init_count > 0 {
                // The head turns while gravity is averaged: rotate each reading into the first
                // sample's frame (trapezoidal gyro, no bias known yet) before summing.
                let prev = *self.sample(seq - 1);
                let dt = (s.t_ns - prev.t_ns) as f64 * 1e-9;
                let w = (v3(prev.gyro_rad_s) + v3(s.gyro_rad_s)) * 0.5;
                self.init_q *= Uq::from_scaled_axis(w * dt);
                self.init_q.renormalize();
            }
            self.init_sum_a += self.init_q * v3(s.accel_m_s2);
            self.init_count += 1;
            if self.init_count >= self.cfg.init_samples.max(1) {
                self.initialise(seq);
            }
            return;
        }
        // Propagate the front to this sample and record the estimate.
        let mut front = self.front;
        self.step(&mut front, s.t_ns, v3(s.gyro_rad_s), v3(s.accel_m_s2));
        front.next_seq = seq + 1;
        self.front = front;
        self.record(seq);
        // Keep the core within the lag window.
        let max_lag_ns = (self.cfg.max_vo_delay_s * 1e9) as i64;
        if self.front.t_ns - self.filt.t_ns > max_lag_ns {
            let mut filt = self.filt;
            self.advance(&mut filt, self.front.t_ns - max_lag_ns);
            self.filt = filt;
        }
        if !self.front.finite() || !self.filt.finite() {
            self.restart();
            return;
        }
        // VO that was waiting for the IMU.
        while let Some(vo) = self.pending.front().copied() {
            if vo.t_ns > s.t_ns {
                break;
            }
            self.pending.pop_front();
            self.process_vo(&vo);
        }
    }

    pub(super) fn push_vo(&mut self, vo: &VoPose) {
        self.counters.vo_received += 1;
        if vo.state == VoState::Lost {
            self.counters.vo_lost += 1;
            return;
        }
        let qn: f32 = vo.q_map_cam.iter().map(|x| x * x).sum();
        if vo
            .p_map_cam
            .iter()
            .chain(vo.q_map_cam.iter())
            .any(|x| !x.is_finite())
            || (qn - 1.0).abs() > 1e-3
        {
            self.counters.vo_invalid += 1;
            return;
        }
        let Some(newest) = self.last_imu_ns else {
            self.counters.vo_late += 1;
            return;
        };
        if self.init_seq.is_none() {
            self.counters.vo_late += 1;
            return;
        }
        if vo.t_ns > newest {
            if self.pending.is_full() {
                self.pending.pop_front();
                self.counters.vo_dropped += 1;
            }
            // Cannot fail: a slot was just freed if it was full.
            let _ = self.pending.push_back(*vo);
            return;
        }
        self.process_vo(vo);
    }

    /// A VO pose whose image time is within the IMU history.
    fn process_vo(&mut self, vo: &VoPose) {
        if vo.t_ns <= self.filt.t_ns {
            self.counters.vo_late += 1;
            return;
        }
        let mut filt = self.filt;
        self.advance(&mut filt, vo.t_ns);
        match filt.map {
            Some(m) if m.id == vo.map_id => {
                let used = self.update(&mut filt, vo);
                if used {
                    self.counters.vo_used += 1;
                    filt.last_vo_ns = Some(vo.t_ns);
                } else {
                    self.counters.vo_rejected += 1;
                    let m = filt.map.as_mut().expect("map checked above");
                    m.rejections += 1;
                }
                if self.align.snap.is_some() {
                    // A new map's window: failures are answered by the alignment.
                    self.try_align(&mut filt, vo, used);
                } else if filt
                    .map
                    .is_some_and(|m| m.rejections >= self.cfg.reanchor_after_rejections.max(1))
                {
                    self.anchor(&mut filt, vo, true, self.cfg.scale_prior);
                    self.counters.vo_reanchors += 1;
                }
            }
            _ => {
                self.align.poses.clear();
                // Align only a map the filter cannot take on alone: one that starts while the
                // velocity is still unknown (start-up, or after long coasting).
                let v_sigma = libm::sqrt(
                    (0..3)
                        .map(|k| filt.cov[(IV + k, IV + k)])
                        .fold(0.0, f64::max),
                );
                self.align.snap = (self.cfg.align_min_poses > 0
                    && v_sigma > self.cfg.align_velocity_sigma_m_s)
                    .then_some(filt);
                // Cannot fail: just cleared, and ALIGN_MAX > 0.
                let _ = self.align.poses.push(*vo);
                self.anchor(&mut filt, vo, false, self.cfg.scale_prior);
                self.counters.vo_resets += 1;
            }
        }
        if !filt.finite() {
            self.restart();
            return;
        }
        self.filt = filt;
        // Re-propagate the front from the updated core through the buffered samples.
        let mut front = filt;
        let mut seq = front.next_seq;
        while seq < self.n_imu {
            let s = *self.sample(seq);
            self.step(&mut front, s.t_ns, v3(s.gyro_rad_s), v3(s.accel_m_s2));
            front.next_seq = seq + 1;
            self.front = front;
            self.record(seq);
            seq += 1;
        }
        self.front = front;
    }

    /// Gravity from the mean specific force; the gauge (see the module doc).
    fn initialise(&mut self, seq: u64) {
        let s = *self.sample(seq);
        // The mean specific force, brought from the first sample's frame to this one's.
        let up = self.init_q.inverse() * (self.init_sum_a / self.init_count as f64);
        if up.norm().is_nan() || up.norm() <= 1.0 {
            // No usable gravity (free fall or a dead sensor): try again.
            self.init_sum_a = V3::zeros();
            self.init_q = Uq::identity();
            self.init_count = 0;
            return;
        }
        let up = up.normalize();
        let mut h = V3::zeros();
        for axis in [V3::x(), V3::y(), V3::z()] {
            let x = self.r_ic * axis;
            h = x - up * x.dot(&up);
            if h.norm() > 0.3 {
                break;
            }
        }
        let h = h.normalize();
        let y = up.cross(&h);
        // Columns: the world axes in IMU coordinates, i.e. R_imu_world.
        let r_iw = M3::from_columns(&[h, y, up]);
        let r_wi = r_iw.transpose();
        let q = Uq::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r_wi));
        let c = &self.cfg;
        let mut cov = Cov::zeros();
        let tiny = 1e-10;
        set3(&mut cov, IP, IP, &(M3::identity() * tiny));
        set3(
            &mut cov,
            IV,
            IV,
            &(M3::identity() * (c.init_velocity_sigma_m_s * c.init_velocity_sigma_m_s)),
        );
        let th_world = M3::from_diagonal(&V3::new(
            c.init_tilt_sigma_rad * c.init_tilt_sigma_rad,
            c.init_tilt_sigma_rad * c.init_tilt_sigma_rad,
            c.init_yaw_sigma_rad * c.init_yaw_sigma_rad,
        ));
        set3(&mut cov, ITH, ITH, &(r_iw * th_world * r_wi));
        set3(
            &mut cov,
            IBG,
            IBG,
            &(M3::identity() * (c.gyro_bias_sigma0 * c.gyro_bias_sigma0)),
        );
        set3(
            &mut cov,
            IBA,
            IBA,
            &(M3::identity() * (c.accel_bias_sigma0 * c.accel_bias_sigma0)),
        );
        let st = State {
            t_ns: s.t_ns,
            p: -(r_wi * self.p_ic),
            v: V3::zeros(),
            q,
            bg: V3::zeros(),
            ba: V3::zeros(),
            map: None,
            cov,
            w_raw: v3(s.gyro_rad_s),
            a_raw: v3(s.accel_m_s2),
            next_seq: seq + 1,
            last_vo_ns: None,
        };
        self.filt = st;
        self.front = st;
        self.init_seq = Some(seq);
        self.record(seq);
    }

    /// Propagates `st` to `t_ns` with the raw reading `(w_raw, a_raw)` there.
    fn step(&self, st: &mut State, t_ns: i64, w_raw: V3, a_raw: V3) {
        let dt = (t_ns - st.t_ns) as f64 * 1e-9;
        if dt <= 0.0 {
            return;
        }
        let c = &self.cfg;
        let w = (st.w_raw + w_raw) * 0.5 - st.bg;
        let a = (st.a_raw + a_raw) * 0.5 - st.ba;
        let dq = Uq::from_scaled_axis(w * dt);
        let r_half = rot(&(st.q * Uq::from_scaled_axis(w * (0.5 * dt))));
        let acc = r_half * a + V3::new(0.0, 0.0, -c.gravity_m_s2);
        // Camera position before the step (the map's yaw pivots about it).
        let p_cam = self.camera_position(st);
        let speed = st.v.norm();
        st.p += st.v * dt + acc * (0.5 * dt * dt);
        st.v += acc * dt;
        st.q *= dq;
        st.q.renormalize();
        st.t_ns = t_ns;
        st.w_raw = w_raw;
        st.a_raw = a_raw;

        // Covariance: P = F P F^T + Q with F = I + sparse blocks. Only the IMU rows/columns
        // (0..15) change, so F P F^T is done on the blocks.
        let mut f = SMatrix::<f64, 15, 15>::identity();
        f.fixed_view_mut::<3, 3>(IP, IV)
            .copy_from(&(M3::identity() * dt));
        f.fixed_view_mut::<3, 3>(IV, ITH)
            .copy_from(&(-(r_half * skew(&a)) * dt));
        f.fixed_view_mut::<3, 3>(IV, IBA).copy_from(&(-r_half * dt));
        f.fixed_view_mut::<3, 3>(ITH, ITH)
            .copy_from(&rot(&dq.inverse()));
        f.fixed_view_mut::<3, 3>(ITH, IBG)
            .copy_from(&(M3::identity() * -dt));
        let pii: SMatrix<f64, 15, 15> = st.cov.fixed_view::<15, 15>(0, 0).into_owned();
        let pim: SMatrix<f64, 15, 7> = st.cov.fixed_view::<15, 7>(0, 15).into_owned();
        let pii = f * pii * f.transpose();
        let pim = f * pim;
        st.cov.fixed_view_mut::<15, 15>(0, 0).copy_from(&pii);
        st.cov.fixed_view_mut::<15, 7>(0, 15).copy_from(&pim);
        st.cov
            .fixed_view_mut::<7, 15>(15, 0)
            .copy_from(&pim.transpose());
        let mut add_diag = |i: usize, var: f64| {
            for k in 0..3 {
                st.cov[(i + k, i + k)] += var;
            }
        };
        add_diag(IV, c.accel_noise_density * c.accel_noise_density * dt);
        add_diag(ITH, c.gyro_noise_density * c.gyro_noise_density * dt);
        add_diag(IBG, c.gyro_bias_walk * c.gyro_bias_walk * dt);
        add_diag(IBA, c.accel_bias_walk * c.accel_bias_walk * dt);
        if let Some(m) = st.map {
            // Yaw of the map about the camera: dtheta_m += e_z w, dp_m += e_z x (p_wm - c) w.
            let mut g = SVector::<f64, 6>::zeros();
            g[2] = 1.0;
            let lever = V3::z().cross(&(m.p_wm - p_cam));
            g.fixed_rows_mut::<3>(3).copy_from(&lever);
            let q_yaw = c.vo_yaw_walk_rad_per_sqrt_s * c.vo_yaw_walk_rad_per_sqrt_s * dt;
            let gg = g * g.transpose() * q_yaw;
            let mut blk = st.cov.fixed_view_mut::<6, 6>(IMT, IMT);
            blk += gg;
            let q_tilt = c.vo_tilt_walk_rad_per_sqrt_s * c.vo_tilt_walk_rad_per_sqrt_s * dt;
            st.cov[(IMT, IMT)] += q_tilt;
            st.cov[(IMT + 1, IMT + 1)] += q_tilt;
            let q_pos = c.vo_drift_m2_per_m * speed * dt
                + c.vo_position_walk_m_per_sqrt_s * c.vo_position_walk_m_per_sqrt_s * dt;
            for k in 0..3 {
                st.cov[(IMP + k, IMP + k)] += q_pos;
            }
            let ws = c.scale_walk_rel_per_sqrt_s * m.s;
            st.cov[(IMS, IMS)] += ws * ws * dt;
        }
    }

    /// Advances `st` through the ring to `target_ns` (interpolating the reading at a target
    /// between samples; holding the last reading beyond the newest sample).
    fn advance(&self, st: &mut State, target_ns: i64) {
        while st.next_seq < self.n_imu {
            let s = *self.sample(st.next_seq);
            if s.t_ns <= target_ns {
                self.step(st, s.t_ns, v3(s.gyro_rad_s), v3(s.accel_m_s2));
                st.next_seq += 1;
            } else {
                if target_ns > st.t_ns {
                    let f = (target_ns - st.t_ns) as f64 / (s.t_ns - st.t_ns) as f64;
                    let w = st.w_raw + (v3(s.gyro_rad_s) - st.w_raw) * f;
                    let a = st.a_raw + (v3(s.accel_m_s2) - st.a_raw) * f;
                    self.step(st, target_ns, w, a);
                }
                return;
            }
        }
        if target_ns > st.t_ns {
            let (w, a) = (st.w_raw, st.a_raw);
            self.step(st, target_ns, w, a);
        }
    }

    /// The camera's world position in `st` (through `T_imu_cam`).
    fn camera_position(&self, st: &State) -> V3 {
        st.p + rot(&st.q) * self.p_ic
    }

    /// `q_world_map` that makes `vo`'s camera orientation agree with `st`'s: how a map is
    /// anchored, and the rotation the alignment fits the map's positions with.
    fn map_rotation(&self, st: &State, vo: &VoPose) -> Uq {
        st.q * self.q_ic * uq_xyzw(vo.q_map_cam.map(|x| x as f64)).inverse()
    }

    /// Anchors a map at `vo` from the current IMU state (state augmentation). `keep_scale`:
    /// the same map jumped (keep the scale and its covariance); otherwise a new map whose scale
    /// is `scale_mean` with the prior's relative standard deviation.
    fn anchor(&self, st: &mut State, vo: &VoPose, keep_scale: bool, scale_mean: f64) {
        let c = &self.cfg;
        let r_wi = rot(&st.q);
        let p_wc = self.camera_position(st);
        let q_wm = self.map_rotation(st, vo);
        let old = st.map.filter(|_| keep_scale);
        let s = old.map_or(scale_mean, |m| m.s);
        let rz = q_wm * v3(vo.p_map_cam);
        let p_wm = p_wc - rz * s;
        // e' = A e (+ noise): IMU errors unchanged; the map's errors follow the camera's.
        let mut a = Cov::identity();
        for r in IMT..N {
            for col in 0..N {
                a[(r, col)] = 0.0;
            }
        }
        set3(&mut a, IMT, ITH, &r_wi);
        set3(&mut a, IMP, IP, &M3::identity());
        set3(
            &mut a,
            IMP,
            ITH,
            &(-(r_wi * skew(&self.p_ic)) + skew(&rz) * r_wi * s),
        );
        if old.is_some() {
            a.fixed_view_mut::<3, 1>(IMP, IMS).copy_from(&(-rz));
            a[(IMS, IMS)] = 1.0;
        }
        let mut cov = a * st.cov * a.transpose();
        // Measurement noise of the anchoring pose.
        let sr2 = c.vo_rotation_sigma_rad * c.vo_rotation_sigma_rad;
        let sp2 = c.vo_position_sigma_m * c.vo_position_sigma_m;
        let k = skew(&rz) * s;
        let mut blk = cov.fixed_view_mut::<3, 3>(IMT, IMT);
        blk += M3::identity() * sr2;
        let mut blk = cov.fixed_view_mut::<3, 3>(IMP, IMP);
        blk += M3::identity() * sp2 + k * k.transpose() * sr2;
        let mut blk = cov.fixed_view_mut::<3, 3>(IMP, IMT);
        blk += k * sr2;
        let mut blk = cov.fixed_view_mut::<3, 3>(IMT, IMP);
        blk += k.transpose() * sr2;
        if old.is_none() {
            let sl = c.scale_prior_rel_sigma * scale_mean;
            let sl2 = sl * sl;
            let j = -rz;
            cov[(IMS, IMS)] = sl2;
            cov.fixed_view_mut::<3, 1>(IMP, IMS).copy_from(&(j * sl2));
            cov.fixed_view_mut::<1, 3>(IMS, IMP)
                .copy_from(&(j.transpose() * sl2));
            let mut blk = cov.fixed_view_mut::<3, 3>(IMP, IMP);
            blk += j * j.transpose() * sl2;
        }
        st.cov = symmetrise(&cov);
        st.map = Some(Map {
            id: vo.map_id,
            q_wm,
            p_wm,
            s,
            rejections: 0,
        });
        st.last_vo_ns = Some(vo.t_ns);
    }

    /// The VO update at `st.t_ns == vo.t_ns`; false when gated out (state unchanged).
    fn update(&self, st: &mut State, vo: &VoPose) -> bool {
        let c = &self.cfg;
        let Some(m) = st.map else {
            return false;
        };
        let r_wi = rot(&st.q);
        let q_wc = st.q * self.q_ic;
        let r_wc = rot(&q_wc);
        let p_wc = st.p + r_wi * self.p_ic;
        let r_wm = rot(&m.q_wm);
        let s = m.s;
        let z = v3(vo.p_map_cam);
        let rz = r_wm * z;
        // Position: the implicit measurement g(x) = p_wc - (s R_wm z + p_wm) = 0 in the world,
        // metres, linear in s; the residual is -g(x_hat), H = dg/dx.
        let q_mc_pred = m.q_wm.inverse() * q_wc;
        let q_mc = uq_xyzw(vo.q_map_cam.map(|x| x as f64));
        let mut res = SVector::<f64, 6>::zeros();
        res.fixed_rows_mut::<3>(0)
            .copy_from(&(rz * s + m.p_wm - p_wc));
        res.fixed_rows_mut::<3>(3)
            .copy_from(&(q_mc_pred.inverse() * q_mc).scaled_axis());
        let mut h = SMatrix::<f64, 6, N>::zeros();
        h.fixed_view_mut::<3, 3>(0, IP).copy_from(&M3::identity());
        h.fixed_view_mut::<3, 3>(0, ITH)
            .copy_from(&(-(r_wi * skew(&self.p_ic))));
        h.fixed_view_mut::<3, 3>(0, IMT).copy_from(&(skew(&rz) * s));
        h.fixed_view_mut::<3, 3>(0, IMP)
            .copy_from(&(-M3::identity()));
        h.fixed_view_mut::<3, 1>(0, IMS).copy_from(&(-rz));
        h.fixed_view_mut::<3, 3>(3, ITH)
            .copy_from(&self.r_ic.transpose());
        h.fixed_view_mut::<3, 3>(3, IMT)
            .copy_from(&(-r_wc.transpose()));
        let sp = c.vo_position_sigma_m;
        let sr = c.vo_rotation_sigma_rad;
        let r = SMatrix::<f64, 6, 6>::from_diagonal(&SVector::<f64, 6>::from_column_slice(&[
            sp * sp,
            sp * sp,
            sp * sp,
            sr * sr,
            sr * sr,
            sr * sr,
        ]));
        let pht = st.cov * h.transpose();
        let s_mat = h * pht + r;
        let Some(chol) = s_mat.cholesky() else {
            return false;
        };
        let sinv_res = chol.solve(&res);
        let d2 = res.dot(&sinv_res);
        if d2.is_nan() || d2 > c.gate_chi2 {
            return false;
        }
        let k = chol.solve(&pht.transpose()).transpose();
        let dx = k * res;
        let ikh = Cov::identity() - k * h;
        let cov = ikh * st.cov * ikh.transpose() + k * r * k.transpose();
        st.cov = symmetrise(&cov);
        st.p += dx.fixed_rows::<3>(IP);
        st.v += dx.fixed_rows::<3>(IV);
        st.q *= Uq::from_scaled_axis(dx.fixed_rows::<3>(ITH).into_owned());
        st.q.renormalize();
        st.bg += dx.fixed_rows::<3>(IBG);
        st.ba += dx.fixed_rows::<3>(IBA);
        let mut m = m;
        m.q_wm = Uq::from_scaled_axis(dx.fixed_rows::<3>(IMT).into_owned()) * m.q_wm;
        m.q_wm.renormalize();
        m.p_wm += dx.fixed_rows::<3>(IMP);
        // A scale stays positive.
        m.s = (m.s + dx[IMS]).max(self.scale_floor());
        m.rejections = 0;
        st.map = Some(m);
        true
    }

    /// Adds `vo` (just processed in `filt`'s map; `used`: passed the gate) to the alignment
    /// window. The map is re-run from its first pose with the fit (scale, velocity, tilt) as
    /// the starting point once the fit pins the scale down, which ends the window; or, with
    /// the window kept open, as soon as the filter fails on the map (a rejected pose or the
    /// scale at its floor: the start-up linearisation went wrong); and with the last fit when
    /// the window is full.
    fn try_align(&mut self, filt: &mut State, vo: &VoPose, used: bool) {
        let full = self.align.poses.push(*vo).is_err() || self.align.poses.len() == ALIGN_MAX;
        let n = self.align.poses.len();
        let floor = self.scale_floor();
        let failing = !used || filt.map.is_some_and(|m| m.s <= floor * 1.5);
        if n < (self.cfg.align_min_poses as usize).max(3) {
            return;
        }
        let Some(fit) = self.align_fit() else {
            if full {
                self.align.snap = None;
            }
            return;
        };
        let confident = fit.rel_sigma <= self.cfg.align_rel_sigma;
        if (confident || failing)
            && let Some(st) = self.realign(&fit)
        {
            *filt = st;
            self.counters.vo_alignments += 1;
        }
        if confident || full {
            self.align.snap = None;
        }
    }

    /// The smallest scale the filter keeps (a scale stays positive).
    fn scale_floor(&self) -> f64 {
        1e-3 * self.cfg.scale_prior.abs().max(1e-9)
    }

    /// The visual-inertial alignment of the window (parent module doc): dead-reckons the
    /// snapshot through the window's IMU samples and fits, by linear least squares,
    /// `s R_wm (z_k - z_0) - dv t_k - da t_k^2 / 2 = c_k - c_0` for the scale `s`, the velocity
    /// correction `dv` and a constant world acceleration error `da` (a tilt or bias error),
    /// with weak priors on `dv` and `da`. `None` when the window left the IMU ring, the fit is
    /// singular, or the scale comes out non-positive.
    fn align_fit(&self) -> Option<AlignFit> {
        let snap = self.align.snap?;
        let poses = &self.align.poses;
        if self.n_imu - snap.next_seq >= IMU_HISTORY as u64 {
            return None;
        }
        let c = &self.cfg;
        let first = poses.first()?;
        let r_wm = rot(&self.map_rotation(&snap, first));
        let c0 = self.camera_position(&snap);
        let z0 = v3(first.p_map_cam);
        let mut st = snap;
        let mut m = SMatrix::<f64, 7, 7>::zeros();
        let mut r = SVector::<f64, 7>::zeros();
        let mut bb = 0.0;
        for vo in poses.iter().skip(1) {
            self.advance(&mut st, vo.t_ns);
            let tau = (vo.t_ns - first.t_ns) as f64 * 1e-9;
            let mut a = SMatrix::<f64, 3, 7>::zeros();
            a.fixed_view_mut::<3, 1>(0, 0)
                .copy_from(&(r_wm * (v3(vo.p_map_cam) - z0)));
            a.fixed_view_mut::<3, 3>(0, 1)
                .copy_from(&(M3::identity() * -tau));
            a.fixed_view_mut::<3, 3>(0, 4)
                .copy_from(&(M3::identity() * (-0.5 * tau * tau)));
            let b = self.camera_position(&st) - c0;
            m += a.transpose() * a;
            r += a.transpose() * b;
            bb += b.dot(&b);
        }
        // Priors relative to the VO noise: the velocity within 3x its initial sigma, the
        // acceleration error within what the tilt prior and the bias tolerance allow.
        let sv = 3.0 * c.init_velocity_sigma_m_s;
        let sa = c.gravity_m_s2 * c.init_tilt_sigma_rad + c.accel_bias_sigma0;
        let s2 = c.vo_position_sigma_m * c.vo_position_sigma_m;
        for k in 1..4 {
            m[(k, k)] += s2 / (sv * sv);
            m[(k + 3, k + 3)] += s2 / (sa * sa);
        }
        let chol = m.cholesky()?;
        let x = chol.solve(&r);
        let s = x[0];
        if !s.is_finite() || s <= 0.0 {
            return None;
        }
        // Noise from the fit's own residuals (model errors included), floored at the VO's.
        let rows = 3 * (poses.len() - 1);
        let ssr = (bb - 2.0 * x.dot(&r) + (x.transpose() * m * x)[0]).max(0.0);
        let sigma2 = (ssr / (rows.saturating_sub(7).max(1)) as f64).max(s2);
        let var_s = sigma2 * chol.inverse()[(0, 0)];
        Some(AlignFit {
            s,
            dv: x.fixed_rows::<3>(1).into_owned(),
            da: x.fixed_rows::<3>(4).into_owned(),
            rel_sigma: libm::sqrt(var_s) / s,
        })
    }

    /// The map re-run from its first pose: the snapshot with the velocity and tilt corrected,
    /// anchored with the aligned scale, then every pose of the window as an ordinary update.
    fn realign(&self, f: &AlignFit) -> Option<State> {
        let mut st = self.align.snap?;
        let poses = &self.align.poses;
        let g = self.cfg.gravity_m_s2;
        // A world tilt phi makes the gravity-compensated acceleration err by
        // (phi_y g, -phi_x g, 0); the fit's `da` is minus that error.
        let phi = V3::new(f.da.y / g, -f.da.x / g, 0.0);
        st.q = Uq::from_scaled_axis(-phi) * st.q;
        st.q.renormalize();
        st.v += f.dv;
        let first = poses.first()?;
        self.anchor(&mut st, first, false, f.s);
        for vo in poses.iter().skip(1) {
            self.advance(&mut st, vo.t_ns);
            if self.update(&mut st, vo) {
                st.last_vo_ns = Some(vo.t_ns);
            }
        }
        st.finite().then_some(st)
    }

    fn health(&self, st: &State) -> FusionHealth {
        let (Some(_), Some(last)) = (st.map, st.last_vo_ns) else {
            return FusionHealth::Initialising;
        };
        let since_s = (st.t_ns - last) as f64 * 1e-9;
        if since_s > self.cfg.lost_after_s {
            FusionHealth::Lost
        } else if since_s > self.cfg.coast_after_s {
            FusionHealth::ImuOnly
        } else if st.map.is_none_or(|m| {
            libm::sqrt(st.cov[(IMS, IMS)]) > self.cfg.scale_converged_rel_sigma * m.s
        }) {
            FusionHealth::Initialising
        } else {
            FusionHealth::Tracking
        }
    }

    /// Records the front's camera estimate as entry `seq`.
    fn record(&mut self, seq: u64) {
        let st = &self.front;
        let r_wi = rot(&st.q);
        let p_wc = st.p + r_wi * self.p_ic;
        let q_wc = st.q * self.q_ic;
        let mut j = SMatrix::<f64, 3, 6>::zeros();
        j.fixed_view_mut::<3, 3>(0, 0).copy_from(&M3::identity());
        j.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&(-(r_wi * skew(&self.p_ic))));
        let mut pp = SMatrix::<f64, 6, 6>::zeros();
        pp.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&st.cov.fixed_view::<3, 3>(IP, IP));
        pp.fixed_view_mut::<3, 3>(0, 3)
            .copy_from(&st.cov.fixed_view::<3, 3>(IP, ITH));
        pp.fixed_view_mut::<3, 3>(3, 0)
            .copy_from(&st.cov.fixed_view::<3, 3>(ITH, IP));
        pp.fixed_view_mut::<3, 3>(3, 3)
            .copy_from(&st.cov.fixed_view::<3, 3>(ITH, ITH));
        let cp = j * pp * j.transpose();
        let cth = r_wi * st.cov.fixed_view::<3, 3>(ITH, ITH) * r_wi.transpose();
        let w_world = r_wi * (st.w_raw - st.bg);
        let qc = q_wc.coords;
        let e = Entry {
            t_ns: st.t_ns,
            p: [p_wc.x as f32, p_wc.y as f32, p_wc.z as f32],
            q: [qc[0] as f32, qc[1] as f32, qc[2] as f32, qc[3] as f32],
            scale: st.map.map_or(self.cfg.scale_prior, |m| m.s) as f32,
            cov_p: [cp[(0, 0)] as f32, cp[(1, 1)] as f32, cp[(2, 2)] as f32],
            cov_th: [cth[(0, 0)] as f32, cth[(1, 1)] as f32, cth[(2, 2)] as f32],
            health: self.health(st),
            map_id: st.map.map(|m| m.id),
            v: [st.v.x as f32, st.v.y as f32, st.v.z as f32],
            w: [w_world.x as f32, w_world.y as f32, w_world.z as f32],
        };
        self.out[(seq % IMU_HISTORY as u64) as usize] = e;
    }

    fn entry(&self, seq: u64) -> &Entry {
        &self.out[(seq % IMU_HISTORY as u64) as usize]
    }

    pub(super) fn camera_at(&self, t_ns: i64) -> Option<CameraEstimate> {
        let first = self.init_seq?;
        let lo = first.max(self.n_imu.saturating_sub(IMU_HISTORY as u64));
        let hi = self.n_imu.checked_sub(1)?;
        if hi < lo {
            return None;
        }
        let (e_lo, e_hi) = (self.entry(lo), self.entry(hi));
        if t_ns < e_lo.t_ns {
            return None;
        }
        if t_ns >= e_hi.t_ns {
            let dt = (t_ns - e_hi.t_ns) as f64 * 1e-9;
            if dt > self.cfg.max_extrapolation_s {
                return None;
            }
            let e = e_hi;
            let p = core::array::from_fn(|k| (e.p[k] as f64 + e.v[k] as f64 * dt) as f32);
            let w = V3::new(e.w[0] as f64, e.w[1] as f64, e.w[2] as f64);
            let q0 = uq_xyzw(e.q.map(|x| x as f64));
            let q = (Uq::from_scaled_axis(w * dt) * q0).coords;
            return Some(estimate(
                t_ns,
                e,
                p,
                [q[0] as f32, q[1] as f32, q[2] as f32, q[3] as f32],
            ));
        }
        // Last entry at or before t (entries are in time order).
        let (mut a, mut b) = (lo, hi);
        while b - a > 1 {
            let mid = a + (b - a) / 2;
            if self.entry(mid).t_ns <= t_ns {
                a = mid;
            } else {
                b = mid;
            }
        }
        let (ea, eb) = (self.entry(a), self.entry(b));
        let f = if eb.t_ns > ea.t_ns {
            ((t_ns - ea.t_ns) as f64 / (eb.t_ns - ea.t_ns) as f64) as f32
        } else {
            0.0
        };
        let p = core::array::from_fn(|k| ea.p[k] + (eb.p[k] - ea.p[k]) * f);
        // Normalised lerp (consecutive samples are milliseconds apart).
        let dot: f32 = (0..4).map(|k| ea.q[k] * eb.q[k]).sum();
        let sign = if dot < 0.0 { -1.0 } else { 1.0 };
        let mut q: [f32; 4] = core::array::from_fn(|k| ea.q[k] + (sign * eb.q[k] - ea.q[k]) * f);
        let n = libm::sqrtf(q.iter().map(|x| x * x).sum());
        q.iter_mut().for_each(|x| *x /= n);
        let near = if f < 0.5 { ea } else { eb };
        let mut est = estimate(t_ns, near, p, q);
        est.cov_p_m2 = core::array::from_fn(|k| ea.cov_p[k] + (eb.cov_p[k] - ea.cov_p[k]) * f);
        est.cov_theta_rad2 =
            core::array::from_fn(|k| ea.cov_th[k] + (eb.cov_th[k] - ea.cov_th[k]) * f);
        Some(est)
    }
}

fn estimate(t_ns: i64, e: &Entry, p: [f32; 3], q: [f32; 4]) -> CameraEstimate {
    CameraEstimate {
        t_ns,
        p_world_cam: p,
        q_world_cam: q,
        scale: e.scale,
        cov_p_m2: e.cov_p,
        cov_theta_rad2: e.cov_th,
        health: e.health,
        map_id: e.map_id,
    }
}

fn symmetrise(p: &Cov) -> Cov {
    (p + p.transpose()) * 0.5
}
