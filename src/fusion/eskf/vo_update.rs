//! The VO aiding source (PX4 EKF2's one file per aiding source): checks of an arriving pose,
//! the wait for the IMU, map changes and anchoring (state augmentation), the gated update with
//! its re-propagation of the front.
use super::{
    Core, Cov, IBA, IBG, IMP, IMS, IMT, IP, ITH, IV, M3, Map, N, NisWindow, State, Uq, V3, rot,
    set3, skew, symmetrise, uq_xyzw, v3,
};
use crate::hal::{VoPose, VoState};
use nalgebra::{SMatrix, SVector};

impl Core {
    pub(in crate::fusion) fn push_vo(&mut self, vo: &VoPose) {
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
    pub(super) fn process_vo(&mut self, vo: &VoPose) {
        if vo.t_ns <= self.filt.t_ns {
            self.counters.vo_late += 1;
            return;
        }
        let mut filt = self.filt;
        self.advance(&mut filt, vo.t_ns);
        match filt.map {
            Some(m) if m.id == vo.map_id => {
                if filt.imu_fault {
                    // The IMU measured nothing trustworthy since the last pose: the map is
                    // still right, the navigation states are not.
                    self.reset_nav(&mut filt, vo);
                    self.counters.nav_resets += 1;
                    self.align.snap = None;
                } else {
                    let (used, d2) = self.update(&mut filt, vo);
                    self.after_update(&mut filt, vo, used, d2);
                }
                if let Some(m) = filt.map.as_mut() {
                    m.prev = Some(*vo);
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
                self.anchor(
                    &mut filt,
                    vo,
                    false,
                    self.cfg.scale_prior,
                    self.cfg.scale_prior_rel_sigma,
                );
                if let Some(m) = filt.map.as_mut() {
                    m.prev = Some(*vo);
                }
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
            self.step_to(&mut front, seq);
            self.front = front;
            self.record(seq);
            seq += 1;
        }
        self.front = front;
    }

    /// `q_world_map` that makes `vo`'s camera orientation agree with `st`'s: how a map is
    /// anchored, and the rotation the alignment fits the map's positions with.
    pub(super) fn map_rotation(&self, st: &State, vo: &VoPose) -> Uq {
        st.q * self.q_ic * uq_xyzw(vo.q_map_cam.map(|x| x as f64)).inverse()
    }

    /// Anchors a map at `vo` from the current IMU state (state augmentation). `keep_scale`:
    /// the same map jumped (keep the scale and its covariance); otherwise a new map whose scale
    /// is `scale_mean` with the relative standard deviation `rel_sigma`.
    pub(super) fn anchor(
        &self,
        st: &mut State,
        vo: &VoPose,
        keep_scale: bool,
        scale_mean: f64,
        rel_sigma: f64,
    ) {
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
            let sl = rel_sigma * scale_mean;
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
            streak: None,
            prev: None,
        });
        st.last_vo_ns = Some(vo.t_ns);
    }

    /// The bookkeeping after a gated update in the current map: counters, the earned run,
    /// the consistency check, the alignment window, and the answer to a run of rejections.
    fn after_update(&mut self, filt: &mut State, vo: &VoPose, used: bool, d2: f64) {
        let c = self.cfg;
        if used {
            self.counters.vo_used += 1;
            self.counters.nis_milli_sum += (d2 * 1000.0) as u64;
            // A coast breaks the run: tracking is earned again (hysteresis).
            if filt
                .last_vo_ns
                .is_some_and(|t| (vo.t_ns - t) as f64 * 1e-9 > c.coast_after_s)
            {
                filt.earned = 0;
            }
            filt.earned = filt.earned.saturating_add(1);
            filt.last_vo_ns = Some(vo.t_ns);
        } else {
            self.counters.vo_rejected += 1;
        }
        let converged = filt
            .map
            .is_some_and(|m| libm::sqrt(filt.cov[(IMS, IMS)]) <= c.scale_converged_rel_sigma * m.s);
        // The camera pose at the first rejection of a run (for `vo_jumped`), only then.
        let streak_start = (!used && filt.map.is_some_and(|m| m.streak.is_none()))
            .then(|| (*vo, self.camera_position(filt), filt.q * self.q_ic));
        let Some(m) = filt.map.as_mut() else {
            return;
        };
        if used {
            m.rejections = 0;
            m.streak = None;
        } else {
            m.rejections += 1;
            if streak_start.is_some() {
                m.streak = streak_start;
            }
        }
        // The consistency check (PX4 EKF2's innovation test ratios over a window), once the
        // map's scale is known: a bias that jumped shows as innovations that are each small
        // enough to pass the gate but too large on average. Gated-out poses stay out of it (a
        // single outlier is the gate's business; a run of them is answered below).
        if converged && used {
            filt.nis.push(d2);
            if filt.nis.full_mean().is_some_and(|x| x > c.nis_alarm_mean) {
                self.counters.nis_alarms += 1;
                self.inflate_biases(filt);
                filt.earned = 0;
                filt.nis = NisWindow::EMPTY;
            }
        }
        if self.align.snap.is_some() {
            // A new map's window: failures are answered by the alignment.
            self.try_align(filt, vo, used);
        } else if filt
            .map
            .is_some_and(|m| m.rejections >= c.reanchor_after_rejections.max(1))
        {
            if self.vo_jumped(filt, vo) {
                self.anchor(filt, vo, true, c.scale_prior, c.scale_prior_rel_sigma);
                self.counters.vo_reanchors += 1;
            } else {
                self.reset_nav(filt, vo);
                self.counters.nav_resets += 1;
            }
            filt.earned = 0;
        }
    }

    /// Whether the VO's motion over the current run of rejections agrees with the filter's
    /// (then the VO jumped: an unannounced relocalisation), or not (then the IMU is wrong).
    fn vo_jumped(&self, st: &State, vo: &VoPose) -> bool {
        let Some(m) = st.map else {
            return false;
        };
        let Some((v0, p0, q0)) = m.streak else {
            return false;
        };
        let d_vo = uq_xyzw(v0.q_map_cam.map(|x| x as f64)).inverse()
            * uq_xyzw(vo.q_map_cam.map(|x| x as f64));
        let d_f = q0.inverse() * (st.q * self.q_ic);
        let rot_err = (d_vo.inverse() * d_f).angle();
        let dp_vo = rot(&m.q_wm) * (v3(vo.p_map_cam) - v3(v0.p_map_cam)) * m.s;
        let dp_f = self.camera_position(st) - p0;
        let pos_err = (dp_vo - dp_f).norm();
        rot_err <= self.cfg.jump_rot_tol_rad
            && pos_err <= self.cfg.jump_pos_tol_m + 0.05 * dp_f.norm()
    }

    /// The biases' covariance back to at least its turn-on value (the estimates kept): after
    /// an inconsistency or a reset the biases may have jumped.
    fn inflate_biases(&self, st: &mut State) {
        let c = &self.cfg;
        for (i, s0) in [(IBG, c.gyro_bias_sigma0), (IBA, c.accel_bias_sigma0)] {
            for k in 0..3 {
                let d = st.cov[(i + k, i + k)];
                st.cov[(i + k, i + k)] = d.max(s0 * s0);
            }
        }
    }

    /// The navigation states reset from `vo` through the current map (which stays: the VO is
    /// right, the IMU's integration is not): position and attitude from the pose, velocity
    /// from the map's previous pose when it is recent, fresh covariances uncorrelated with the
    /// map, the biases' inflated. `Tracking` must then be earned again.
    pub(super) fn reset_nav(&self, st: &mut State, vo: &VoPose) {
        let c = &self.cfg;
        let Some(mut m) = st.map else {
            return;
        };
        let r_wm = rot(&m.q_wm);
        let world = |p: [f32; 3]| r_wm * v3(p) * m.s + m.p_wm;
        let p_wc = world(vo.p_map_cam);
        let q_wc = m.q_wm * uq_xyzw(vo.q_map_cam.map(|x| x as f64));
        st.q = q_wc * self.q_ic.inverse();
        st.q.renormalize();
        st.p = p_wc - rot(&st.q) * self.p_ic;
        let recent = m.prev.filter(|pv| {
            pv.map_id == vo.map_id && pv.t_ns < vo.t_ns && (vo.t_ns - pv.t_ns) as f64 * 1e-9 <= 0.25
        });
        let (v, sv) = match recent {
            Some(pv) => {
                let dt = (vo.t_ns - pv.t_ns) as f64 * 1e-9;
                ((p_wc - world(pv.p_map_cam)) / dt, 0.3)
            }
            None => (V3::zeros(), c.init_velocity_sigma_m_s),
        };
        st.v = v;
        for i in 0..IMT {
            for j in 0..N {
                st.cov[(i, j)] = 0.0;
                st.cov[(j, i)] = 0.0;
            }
        }
        let sp = c.vo_position_sigma_m + 0.01;
        let sth = c.vo_rotation_sigma_rad + 0.02;
        for k in 0..3 {
            st.cov[(IP + k, IP + k)] = sp * sp;
            st.cov[(IV + k, IV + k)] = sv * sv;
            st.cov[(ITH + k, ITH + k)] = sth * sth;
            st.cov[(IBG + k, IBG + k)] = c.gyro_bias_sigma0 * c.gyro_bias_sigma0;
            st.cov[(IBA + k, IBA + k)] = c.accel_bias_sigma0 * c.accel_bias_sigma0;
        }
        m.rejections = 0;
        m.streak = None;
        st.map = Some(m);
        st.imu_fault = false;
        st.earned = 0;
        st.nis = NisWindow::EMPTY;
        st.last_vo_ns = Some(vo.t_ns);
    }

    /// The VO update at `st.t_ns == vo.t_ns`: whether it was used (false: gated out, the state
    /// unchanged) and its normalised innovation square.
    pub(super) fn update(&self, st: &mut State, vo: &VoPose) -> (bool, f64) {
        let c = &self.cfg;
        let Some(m) = st.map else {
            return (false, f64::INFINITY);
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
            return (false, f64::INFINITY);
        };
        let sinv_res = chol.solve(&res);
        let d2 = res.dot(&sinv_res);
        if d2.is_nan() {
            return (false, f64::INFINITY);
        }
        if d2 > c.gate_chi2 {
            return (false, d2);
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
        st.map = Some(m);
        (true, d2)
    }
}
