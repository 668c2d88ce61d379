//! Zero heap allocations inside encode, decode, the decoder Jacobian and the local and global
//! solves: a counting global allocator wraps `System`, and the counter must not move across
//! the calls (the solver and its inputs are set up before the count starts).
mod alloc_support;

mod prior_support;

use alloc_support::count;
use egopose::camera::{Calibration, CropMap};
use egopose::prior::{self, C, J, Scratch, SeqVae, T};
use egopose::solve::{Config, HeatmapView, Observation, Solver, Status};
use prior_support::{Net, moving_mean_segment};

#[global_allocator]
static GLOBAL: alloc_support::Counting = alloc_support::Counting;

const H: usize = 16;
const D: usize = 8;
const SIDE: usize = 64;

/// One test function only: the harness runs tests on threads, and another test's setup would
/// allocate inside this one's window.
#[test]
fn encode_decode_jacobian_and_solves_allocate_nothing() {
    let net = Net::random(H, D, 0.2, 3);
    let vae: SeqVae<'_, H, D> = net.vae();
    let seg = moving_mean_segment(1, 0.04);
    let calib = Calibration::default_egowholemocap();
    let crop = CropMap::new(&calib, 4 * SIDE as u32);
    let maps = vec![0.25f32; T * J * SIDE * SIDE];
    let view = HeatmapView::new(&maps, SIDE, crop).unwrap();
    let obs = Observation::Heatmaps {
        calib: &calib,
        maps: view,
    };
    let mut scratch = Box::new(Scratch::<H, D>::new());
    let mut jac = Box::new([[[0.0f32; D]; C]; T]);
    let mut solver = Box::new(Solver::new(vae));
    let mut out = [[[0.0f32; 3]; J]; T];
    let cfg = Config::DEFAULT;
    // Warm-up outside the count (nothing here should allocate either, but lazy statics of the
    // test harness might).
    solver.solve(&seg, &obs, &cfg, &mut out);

    // The counter sees this thread's allocations (so a zero below means something).
    let (v, n) = count(|| std::hint::black_box(vec![1u8; 64]));
    assert_eq!(
        (v.len(), n),
        (64, 1),
        "the counting allocator missed an allocation"
    );

    let (z, n) = count(|| vae.encode(&seg, &mut scratch));
    assert_eq!(n, 0, "encode allocated");
    let (_, n) = count(|| vae.decode(&z, &mut scratch, &mut out));
    assert_eq!(n, 0, "decode allocated");
    let (_, n) = count(|| vae.decode_with_jacobian(&z, &mut scratch, &mut out, &mut jac));
    assert_eq!(n, 0, "decoder Jacobian allocated");
    let (r, n) = count(|| solver.solve(&seg, &obs, &cfg, &mut out));
    assert_eq!(n, 0, "local solve allocated");
    assert_eq!(r.status, Status::Solved);
    let (r, n) = count(|| solver.solve_global(&seg, 0.7, [0.1, 0.2, 1.6], &cfg, &mut out));
    assert_eq!(n, 0, "global solve allocated");
    assert_eq!(r.status, Status::Solved);
    println!(
        "solver state: {} bytes (H = {H}, D = {D}); scratch {} bytes",
        std::mem::size_of::<Solver<SeqVae<'static, H, D>, D>>(),
        std::mem::size_of::<Scratch<H, D>>()
    );

    // The shipped priors, local and global.
    let mut local = Box::new(Solver::new(prior::LOCAL));
    let mut global = Box::new(Solver::new(prior::GLOBAL));
    local.solve(&seg, &obs, &cfg, &mut out);
    let (r, n) = count(|| local.solve(&seg, &obs, &cfg, &mut out));
    assert_eq!(
        (n, r.status),
        (0, Status::Solved),
        "shipped local solve allocated"
    );
    let (r, n) = count(|| global.solve_global(&seg, -2.0, [3.0, 1.0, 1.7], &cfg, &mut out));
    assert_eq!(
        (n, r.status),
        (0, Status::Solved),
        "shipped global solve allocated"
    );
    println!(
        "shipped solver state: local {} bytes (H = {}, D = {}), global {} bytes (H = {}, D = {})",
        std::mem::size_of_val(&*local),
        prior::LOCAL_HIDDEN,
        prior::LOCAL_LATENT,
        std::mem::size_of_val(&*global),
        prior::GLOBAL_HIDDEN,
        prior::GLOBAL_LATENT
    );
}
