//! The Riccati backend against the Clarabel reference: on the QPs of the real RTI loop, in the
//! closed loop, and in the verdicts on every shipped world; and the steady-state control loop's
//! allocations.

use quadpulley::model::NU;
use quadpulley::ocp::Ocp;
use quadpulley::sim;
use quadpulley::solver::qp::{QpSolution, QpSolver, QpStatus, riccati::RiccatiQp};
use quadpulley::solver::{self as qsolver, Mpc, qp::clarabel::ClarabelQp};
use quadpulley::world::{QpBackend, SolverMode, World};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

/// Counts allocations per thread (tests run in parallel threads).
struct Counting;
thread_local! {
    static ALLOCS: Cell<usize> = const { Cell::new(0) };
}
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        unsafe { System.dealloc(p, l) }
    }
}
#[global_allocator]
static GLOBAL: Counting = Counting;

fn world_with(qp: QpBackend) -> World {
    let mut w = World::default_world();
    w.spec.mpc.qp = qp;
    w
}

#[test]
fn riccati_and_clarabel_agree_on_the_qps_of_the_rti_loop() {
    let wc = world_with(QpBackend::Clarabel);
    let wr = world_with(QpBackend::Riccati);
    let ocp = Ocp::from_world(&wc);
    let u0 = ocp.u_des;
    // the loop runs on tight Clarabel; every QP it meets is solved again by both backends
    let mut mc = Mpc::new(
        ocp,
        qsolver::settings(&wc),
        Box::new(ClarabelQp::with_tolerance(1e-11)),
        &wc.spec.initial.state(),
        &u0,
    );
    let mut mr = sim::controller(&wr);
    let mut wv = world_with(QpBackend::Riccati);
    wv.spec.mpc.mode = SolverMode::Converged;
    let mut mv = sim::controller(&wv);
    let mut riccati = RiccatiQp::new();
    riccati.settings.tol_comp = 1e-13;
    let mut reference = ClarabelQp::with_tolerance(1e-11);
    let n = wc.spec.mpc.horizon;
    let (mut sa, mut sb) = (QpSolution::new(n), QpSolution::new(n));
    let mut plant = sim::plant(&wc);
    let sub = (wc.spec.mpc.dt / wc.spec.simulation.step).round() as usize;
    let mut worst_qp: f64 = 0.0;
    // per window (the first second, the second one): how far the default Riccati loop's inputs
    // are from the tight Clarabel loop's, and how far the RTI itself is from SQP solved to
    // convergence at the same states
    let (mut backend_gap, mut rti_gap) = ([0.0f64; 2], [0.0f64; 2]);
    // 2 s: the approach, reeling in and the tunnel entrance
    for i in 0..50 {
        let t = i as f64 * wc.spec.mpc.dt;
        let x = plant.measure();
        let (uc, ic) = mc.step(t, &x);
        let (ur, ir) = mr.step(t, &x);
        let (uv, _) = mv.step(t, &x);
        assert!(
            ic.qp_status.is_usable() && ir.qp_status.is_usable(),
            "step {i}: {ic:?} {ir:?}"
        );
        let qp = mc.last_qp();
        assert_eq!(
            riccati.solve(qp, &mut sa).status,
            QpStatus::Solved,
            "step {i}"
        );
        assert_eq!(
            reference.solve(qp, &mut sb).status,
            QpStatus::Solved,
            "step {i}"
        );
        let scale = sb
            .dx
            .iter()
            .map(|v| v.amax())
            .chain(sb.du.iter().map(|v| v.amax()))
            .fold(1e-3, f64::max);
        for k in 0..n {
            worst_qp = worst_qp
                .max((sa.dx[k] - sb.dx[k]).amax() / scale)
                .max((sa.du[k] - sb.du[k]).amax() / scale);
        }
        for j in 0..NU {
            let win = usize::from(i >= 25);
            let rel = |a: f64| (uc[j] - a).abs() / (1.0 + uc[j].abs());
            backend_gap[win] = backend_gap[win].max(rel(ur[j]));
            rti_gap[win] = rti_gap[win].max(rel(uv[j]));
        }
        for _ in 0..sub {
            plant.advance(&uc, &Default::default()).unwrap();
        }
    }
    assert!(
        worst_qp < 1e-6,
        "QP solutions differ by {worst_qp} (relative to the step size)"
    );
    // The default Riccati loop stops its QPs at the RTI tolerances (1e-5 stationarity), and the
    // RTI carries that residual into the next linearization. Justified tolerance: the effect on
    // the applied inputs is below 1 % of the RTI's own inexactness in each window (measured:
    // 2.2e-4 against 0.78 in the first second, 1.5e-7 against 2.5e-4 in the second), and below
    // 1e-3 relative.
    for win in 0..2 {
        assert!(
            backend_gap[win] < 1e-3 && backend_gap[win] < 1e-2 * rti_gap[win],
            "window {win}: inputs differ by {} between the backends, the RTI is {} from \
             converged SQP",
            backend_gap[win],
            rti_gap[win]
        );
    }
}

#[test]
fn riccati_closed_loop_passes_like_clarabel_and_allocates_nothing_per_step() {
    let w = world_with(QpBackend::Riccati);
    let mut mpc = sim::controller(&w);
    let mut plant = sim::plant(&w);
    let sub = (w.spec.mpc.dt / w.spec.simulation.step).round() as usize;
    let mut counted = 0;
    for i in 0..60 {
        let t = i as f64 * w.spec.mpc.dt;
        let x = plant.measure();
        let before = ALLOCS.with(|c| c.get());
        let (u, info) = mpc.step(t, &x);
        if i >= 5 {
            counted += ALLOCS.with(|c| c.get()) - before;
        }
        assert!(info.qp_status.is_usable());
        for _ in 0..sub {
            plant.advance(&u, &Default::default()).unwrap();
        }
    }
    assert_eq!(
        counted, 0,
        "the control step allocated {counted} times in 55 steady-state steps"
    );
    // and the whole run passes the gate as the Clarabel one does, on the same path
    let closed_loop = |w: &World| {
        let mut mpc = sim::controller(w);
        let mut plant = sim::plant(w);
        let r = sim::run(w, plant.as_mut(), &mut mpc);
        let rep = quadpulley::report::build(w, &r);
        (r, rep)
    };
    let (r, rep) = closed_loop(&w);
    let (rc, repc) = closed_loop(&world_with(QpBackend::Clarabel));
    assert!(rep.passed, "riccati: {:?}", rep.checks);
    assert!(repc.passed, "clarabel: {:?}", repc.checks);
    assert_eq!(r.samples.len(), rc.samples.len());
    // the two loops solve the same QPs to their tolerances, so the flights stay close
    let far = r
        .samples
        .iter()
        .zip(&rc.samples)
        .map(|(a, b)| (0..3).map(|k| (a.x[k] - b.x[k]).abs()).fold(0.0, f64::max))
        .fold(0.0, f64::max);
    assert!(far < 0.02, "the loads' paths differ by {far} m");
}

#[test]
fn the_constrained_control_step_allocates_nothing_either() {
    let w = World::from_path(
        &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("worlds/paper-fig4c.toml"),
    )
    .unwrap();
    let w = quadpulley::sweep::with_overrides(
        &w,
        &[
            "mpc.obstacle_method=constraints".into(),
            "mpc.bounds.tilt_rad=0.8".into(),
            "mpc.bounds.body_rate_radps=20.0".into(),
        ],
    )
    .unwrap();
    let mut mpc = sim::controller(&w);
    let mut plant = sim::plant(&w);
    let sub = (w.spec.mpc.dt / w.spec.simulation.step).round() as usize;
    let (mut counted, mut rows) = (0, 0);
    // through the tunnel's entrance, where the rows are on
    for i in 0..50 {
        let t = i as f64 * w.spec.mpc.dt;
        let x = plant.measure();
        let before = ALLOCS.with(|c| c.get());
        let (u, info) = mpc.step(t, &x);
        if i >= 5 {
            counted += ALLOCS.with(|c| c.get()) - before;
            rows += mpc.last_qp().gd.iter().filter(|d| d.is_finite()).count();
        }
        assert!(info.qp_status.is_usable(), "step {i}");
        for _ in 0..sub {
            plant.advance(&u, &Default::default()).unwrap();
        }
    }
    assert!(rows > 1000, "the rows were on: {rows}");
    assert_eq!(
        counted, 0,
        "the constrained step allocated {counted} times in 45 steps"
    );
}

#[test]
fn both_backends_give_the_same_verdict_on_every_shipped_world() {
    use rayon::prelude::*;
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("worlds");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .expect("worlds/")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    let verdicts: Vec<(String, bool, bool)> = files
        .par_iter()
        .map(|f| {
            let w = World::from_path(f).expect("a shipped world loads");
            let passes = |qp| {
                let mut w = w.clone();
                w.spec.mpc.qp = qp;
                let mut mpc = sim::controller(&w);
                let mut plant = sim::plant(&w);
                let r = sim::run(&w, plant.as_mut(), &mut mpc);
                quadpulley::report::build(&w, &r).passed
            };
            (
                f.file_name().unwrap().to_string_lossy().into_owned(),
                passes(QpBackend::Riccati),
                passes(QpBackend::Clarabel),
            )
        })
        .collect();
    assert!(verdicts.len() >= 10, "{verdicts:?}");
    let differ: Vec<_> = verdicts.iter().filter(|v| v.1 != v.2).collect();
    assert!(
        differ.is_empty(),
        "(world, riccati passes, clarabel passes): {differ:?}"
    );
    // not vacuous: the library holds passing and failing worlds
    assert!(verdicts.iter().any(|v| v.1) && verdicts.iter().any(|v| !v.1));
}
