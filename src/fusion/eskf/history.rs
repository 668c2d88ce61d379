//! Health and the output history: the health of a state, the ring of camera estimates (one per
//! IMU sample) and the interpolation that answers `camera_at`.
use super::{Core, Entry, IMS, IMU_HISTORY, IP, ITH, M3, State, Uq, V3, rot, skew, uq_xyzw};
use crate::fusion::{CameraEstimate, FusionHealth};
use nalgebra::SMatrix;

impl Core {
    pub(super) fn health(&self, st: &State) -> FusionHealth {
        let (Some(_), Some(last)) = (st.map, st.last_vo_ns) else {
            return FusionHealth::Initialising;
        };
        let since_s = (st.t_ns - last) as f64 * 1e-9;
        if since_s > self.cfg.lost_after_s {
            FusionHealth::Lost
        } else if since_s > self.cfg.coast_after_s || st.imu_fault {
            FusionHealth::ImuOnly
        } else if st.map.is_none_or(|m| {
            libm::sqrt(st.cov[(IMS, IMS)]) > self.cfg.scale_converged_rel_sigma * m.s
        }) {
            FusionHealth::Initialising
        } else if st.earned < self.cfg.recover_poses {
            FusionHealth::Recovering
        } else {
            FusionHealth::Tracking
        }
    }

    /// Records the front's camera estimate as entry `seq`.
    pub(super) fn record(&mut self, seq: u64) {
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

    pub(super) fn entry(&self, seq: u64) -> &Entry {
        &self.out[(seq % IMU_HISTORY as u64) as usize]
    }

    pub(in crate::fusion) fn camera_at(&self, t_ns: i64) -> Option<CameraEstimate> {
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
        // Between two estimates the worse health holds: across an IMU gap the pose is an
        // interpolation of nothing measured.
        est.health = worse(ea.health, eb.health);
        est.cov_p_m2 = core::array::from_fn(|k| ea.cov_p[k] + (eb.cov_p[k] - ea.cov_p[k]) * f);
        est.cov_theta_rad2 =
            core::array::from_fn(|k| ea.cov_th[k] + (eb.cov_th[k] - ea.cov_th[k]) * f);
        Some(est)
    }
}

/// The less trustworthy of two healths.
fn worse(a: FusionHealth, b: FusionHealth) -> FusionHealth {
    let rank = |h: FusionHealth| match h {
        FusionHealth::Tracking => 0,
        FusionHealth::Recovering => 1,
        FusionHealth::Initialising => 2,
        FusionHealth::ImuOnly => 3,
        FusionHealth::Lost => 4,
    };
    if rank(a) >= rank(b) { a } else { b }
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
