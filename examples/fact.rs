use quadpulley::sim;
use quadpulley::solver::qp::{QpSolution, QpSolver, riccati::RiccatiQp};
use quadpulley::world::World;
fn main() {
    let w = World::default_world();
    let mut mpc = sim::controller(&w);
    let mut plant = sim::plant(&w);
    for i in 0..30 {
        let x = plant.measure();
        let (u, _) = mpc.step(i as f64 * 0.04, &x);
        for _ in 0..40 {
            plant.advance(&u, &Default::default()).unwrap();
        }
    }
    let qp = mpc.last_qp().clone();
    let mut r = RiccatiQp::new();
    let mut sol = QpSolution::new(60);
    r.solve(&qp, &mut sol);
    let t = std::time::Instant::now();
    for _ in 0..200 {
        r.profile_factorize(&qp);
    }
    println!(
        "factorize {:.3} ms",
        t.elapsed().as_secs_f64() / 200.0 * 1e3
    );
}
