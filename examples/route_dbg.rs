fn main() {
    let w = quadpulley::world::World::from_path(std::path::Path::new("worlds/paper-fig2.toml")).unwrap();
    let w = quadpulley::sweep::with_overrides(&w, &["mpc.obstacle_method=constraints".into()]).unwrap();
    let c = quadpulley::ocp::Collision::from_world(&w).unwrap();
    let mut rdr = csv::Reader::from_path("/tmp/qt/c1/trajectory.csv").unwrap();
    for rec in rdr.records() {
        let rec = rec.unwrap();
        let t: f64 = rec[0].parse().unwrap();
        if !(1.05..1.3).contains(&t) { continue; }
        let x: [f64; 20] = std::array::from_fn(|i| rec[1 + i].parse().unwrap());
        println!("{t:.3} {:?} audit {}", c.distances(t, &x), &rec[37]);
    }
}
