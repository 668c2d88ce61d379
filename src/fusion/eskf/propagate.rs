//! IMU propagation: accepting samples (range, order and gap checks), finding gravity at
//! start-up (the gauge), the trapezoidal state and covariance step, advancing a state through
//! the IMU ring. PX4 EKF2 keeps the same in its IMU-side files.
use super::{
    Core, Cov, IBA, IBG, IMP, IMS, IMT, IMU_HISTORY, IP, ITH, IV, M3, MAX_ACCEL_M_S2,
    MAX_GYRO_RAD_S, NisWindow, State, Uq, V3, rot, set3, skew, v3,
};
use crate::hal::ImuSample;
use nalgebra::{Rotation3, SMatrix, SVector};

impl Core {
    pub(in crate::fusion) fn push_imu(&mut self, s: &ImuSample) {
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
        let mut unmeasured = self.saturated(&v3(s.gyro_rad_s), &v3(s.accel_m_s2));
        if unmeasured {
            self.counters.imu_saturated += 1;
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
            unmeasured |= dt_s > self.cfg.imu_reset_gap_s;
        }
        let seq = self.n_imu;
        self.imu[(seq % IMU_HISTORY as u64) as usize] = *s;
        self.unmeasured[(seq % IMU_HISTORY as u64) as usize] = unmeasured;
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
        self.step_to(&mut front, seq);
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

    /// Gravity from the mean specific force; the gauge (see the module doc).
    pub(super) fn initialise(&mut self, seq: u64) {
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
            imu_fault: false,
            earned: 0,
            nis: NisWindow::EMPTY,
        };
        self.filt = st;
        self.front = st;
        self.init_seq = Some(seq);
        self.record(seq);
    }

    /// Propagates `st` to `t_ns` with the raw reading `(w_raw, a_raw)` there.
    pub(super) fn step(&self, st: &mut State, t_ns: i64, w_raw: V3, a_raw: V3) {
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
    pub(super) fn advance(&self, st: &mut State, target_ns: i64) {
        while st.next_seq < self.n_imu {
            let s = *self.sample(st.next_seq);
            if s.t_ns <= target_ns {
                self.step_to(st, st.next_seq);
            } else {
                if target_ns > st.t_ns {
                    self.mark_unmeasured(st, st.next_seq);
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

    /// Propagates `st` through ring sample `seq` (its next one).
    pub(super) fn step_to(&self, st: &mut State, seq: u64) {
        let s = *self.sample(seq);
        self.mark_unmeasured(st, seq);
        self.step(st, s.t_ns, v3(s.gyro_rad_s), v3(s.accel_m_s2));
        st.next_seq = seq + 1;
    }

    /// Flags `st`'s navigation states as a guess when the interval ending at sample `seq` was
    /// not measured: a gap longer than [`crate::fusion::FusionConfig::imu_reset_gap_s`] before
    /// it, or a reading at the rail. A VO pose resets them (`reset_nav`).
    fn mark_unmeasured(&self, st: &mut State, seq: u64) {
        if self.unmeasured[(seq % IMU_HISTORY as u64) as usize] {
            st.imu_fault = true;
        }
    }

    /// Whether a reading is at the rail of the sensor's range on any axis.
    pub(super) fn saturated(&self, w: &V3, a: &V3) -> bool {
        let c = &self.cfg;
        let f = c.saturation_fraction;
        w.iter().any(|x| x.abs() >= f * c.gyro_full_scale_rad_s)
            || a.iter().any(|x| x.abs() >= f * c.accel_full_scale_m_s2)
    }

    /// The camera's world position in `st` (through `T_imu_cam`).
    pub(super) fn camera_position(&self, st: &State) -> V3 {
        st.p + rot(&st.q) * self.p_ic
    }
}
