//! The visual-inertial alignment of a new map (parent module doc of [`crate::fusion`], "Aligning a
//! new map"): the window of its first poses, the linear least-squares fit of scale, velocity and
//! acceleration error, and the re-run of the map from its first pose.
use super::{ALIGN_MAX, AlignFit, Core, IMU_HISTORY, M3, State, Uq, V3, rot, v3};
use crate::hal::VoPose;
use nalgebra::{SMatrix, SVector};

impl Core {
    /// Adds `vo` (just processed in `filt`'s map; `used`: passed the gate) to the alignment
    /// window. The map is re-run from its first pose with the fit (scale, velocity, tilt) as
    /// the starting point once the fit pins the scale down, which ends the window; or, with
    /// the window kept open, as soon as the filter fails on the map (a rejected pose or the
    /// scale at its floor: the start-up linearisation went wrong); and with the last fit when
    /// the window is full.
    pub(super) fn try_align(&mut self, filt: &mut State, vo: &VoPose, used: bool) {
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
    pub(super) fn scale_floor(&self) -> f64 {
        1e-3 * self.cfg.scale_prior.abs().max(1e-9)
    }

    /// The visual-inertial alignment of the window (parent module doc): dead-reckons the
    /// snapshot through the window's IMU samples and fits, by linear least squares,
    /// `s R_wm (z_k - z_0) - dv t_k - da t_k^2 / 2 = c_k - c_0` for the scale `s`, the velocity
    /// correction `dv` and a constant world acceleration error `da` (a tilt or bias error),
    /// with weak priors on `dv` and `da`. `None` when the window left the IMU ring, the fit is
    /// singular, or the scale comes out non-positive.
    pub(super) fn align_fit(&self) -> Option<AlignFit> {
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
    pub(super) fn realign(&self, f: &AlignFit) -> Option<State> {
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
        self.anchor(&mut st, first, false, f.s, self.cfg.scale_prior_rel_sigma);
        for vo in poses.iter().skip(1) {
            self.advance(&mut st, vo.t_ns);
            if self.update(&mut st, vo).0 {
                st.last_vo_ns = Some(vo.t_ns);
                st.earned = st.earned.saturating_add(1);
            }
        }
        st.finite().then_some(st)
    }
}
