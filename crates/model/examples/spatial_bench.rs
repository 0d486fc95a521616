//! nerve's spatial model per call, as ../shared/pinocchio-bench/bench.cpp times Pinocchio's:
//! rnea (inverse dynamics), crba (M), the Coriolis matrix, gravity and the tip's Jacobian
//! (and nerve's own: M, C, G, J and dJ dq in one call, and forward dynamics by the
//! articulated-body algorithm beside the Cholesky solve of M) over 1000 random states (q in [-1, 1], dq and ddq in [-1, 1]), the median of 5 blocks of
//! 200 000 calls. Run it in release, in the same minutes as Pinocchio's:
//!
//!     cargo run --release -p nerve-model --example spatial_bench -- URDF TIP
//!     ../shared/pinocchio-bench/run.sh

use std::hint::black_box;
use std::time::Instant;

use nalgebra::{DMatrix, DVector};
use nerve_model::urdf::from_urdf_file;

fn per_call_ns(mut f: impl FnMut(usize), n: usize) -> f64 {
    let mut blocks: Vec<f64> = (0..5)
        .map(|_| {
            let t0 = Instant::now();
            for i in 0..n {
                f(i);
            }
            t0.elapsed().as_nanos() as f64 / n as f64
        })
        .collect();
    blocks.sort_by(f64::total_cmp);
    blocks[2]
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let [_, urdf, tip] = args.as_slice() else {
        eprintln!("usage: spatial_bench URDF TIP");
        std::process::exit(2);
    };
    let arm = from_urdf_file(std::path::Path::new(urdf), tip).unwrap_or_else(|e| {
        eprintln!("{urdf}: {e}");
        std::process::exit(1);
    });
    let model = &arm.model;
    let n = model.dof();
    let mut seed = 1u64;
    let mut uniform = move || {
        seed = seed
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        2.0 * ((seed >> 11) as f64 / (1u64 << 53) as f64) - 1.0
    };
    let states: Vec<[DVector<f64>; 3]> = (0..1000)
        .map(|_| [(); 3].map(|_| DVector::from_fn(n, |_, _| uniform())))
        .collect();
    let at = |i: usize| &states[i % states.len()];
    let iters = 200_000;
    let (mut m, mut c) = (DMatrix::zeros(n, n), DMatrix::zeros(n, n));
    let (mut tau, mut g) = (DVector::zeros(n), DVector::zeros(n));
    let mut j = DMatrix::zeros(6, n);
    let rnea = per_call_ns(
        |i| {
            let [q, dq, ddq] = at(i);
            model.inverse_dynamics(q, dq, ddq, &mut tau);
            black_box(&tau);
        },
        iters,
    );
    let crba = per_call_ns(
        |i| {
            model.mass_matrix(&at(i)[0], &mut m);
            black_box(&m);
        },
        iters,
    );
    let coriolis = per_call_ns(
        |i| {
            let [q, dq, _] = at(i);
            model.coriolis_matrix(q, dq, &mut c);
            black_box(&c);
        },
        iters,
    );
    let gravity = per_call_ns(
        |i| {
            model.gravity(&at(i)[0], &mut g);
            black_box(&g);
        },
        iters,
    );
    let jacobian = per_call_ns(
        |i| {
            model.tip_jacobian(&at(i)[0], &mut j);
            black_box(&j);
        },
        iters,
    );
    let terms = per_call_ns(
        |i| {
            let [q, dq, _] = at(i);
            black_box(model.terms(q, dq, &mut m, &mut c, &mut g, &mut j));
        },
        iters,
    );
    let aba = per_call_ns(
        |i| {
            let [q, dq, ddq] = at(i);
            model.articulated_body(q, dq, ddq, 0, &mut tau);
            black_box(&tau);
        },
        iters,
    );
    let cholesky = per_call_ns(
        |i| {
            let [q, dq, ddq] = at(i);
            let _ = model.forward_dynamics(q, dq, ddq, &mut m, &mut tau);
            black_box(&tau);
        },
        iters,
    );
    println!(
        "{urdf} n {n}: rnea {rnea:.0} ns, crba {crba:.0} ns, coriolis {coriolis:.0} ns, \
         gravity {gravity:.0} ns, tip jacobian {jacobian:.0} ns"
    );
    println!(
        "sum M + C + G + J: {:.0} ns",
        crba + coriolis + gravity + jacobian
    );
    println!(
        "one call M + C + G + J + dJ dq: {terms:.0} ns; forward dynamics: articulated body \
         {aba:.0} ns, Cholesky {cholesky:.0} ns"
    );
}
