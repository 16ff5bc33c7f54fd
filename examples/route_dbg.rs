fn main() {
    let w = quadpulley::world::World::from_path(std::path::Path::new("worlds/paper-fig4c.toml")).unwrap();
    let w = quadpulley::sweep::with_overrides(&w, &["mpc.obstacle_method=constraints".into()]).unwrap();
    let r = quadpulley::ocp::Route::plan(&w).unwrap();
    for i in (0..r.points.len()).step_by(10) { println!("{i} {:?}", r.points[i]); }
}
