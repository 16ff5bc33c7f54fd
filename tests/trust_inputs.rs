//! World files, `--set` values and sweep specs as untrusted input: ranges where parry and the
//! model are sound, caps checked before any work, messages in the user's words that name the
//! field.

mod common;
use common::{bin, tmp};

use proptest::prelude::*;
use quadpulley::world::World;
use std::path::Path;

/// What a message must never hold: Rust type names and serde's jargon.
const RUST_WORDS: &[&str] = &[
    "struct ",
    "enum ",
    "usize",
    "u64",
    "f64",
    "i64",
    "variant",
    "Vec<",
    "Option<",
    "invalid type",
];

fn rust_word(m: &str) -> Option<&'static str> {
    RUST_WORDS.iter().copied().find(|w| m.contains(w))
}

fn set(w: &World, sets: &[&str]) -> Result<World, quadpulley::world::WorldError> {
    w.with_overrides(&sets.iter().map(|s| s.to_string()).collect::<Vec<_>>())
}

#[test]
fn a_huge_body_is_refused_before_parry_sees_it() {
    let w = World::default_world();
    let e = set(&w, &["vehicle.body_size[0]=1e200"]).unwrap_err();
    assert_eq!(e.field, "vehicle.body_size[0]", "{e}");
    assert!(e.message.contains("[1e-3, 1000] m"), "{e}");
    // the binary: `check` refuses it, and so does `run`, before any work and without a panic
    let out = tmp("huge-body");
    for cmd in ["check", "run"] {
        let mut c = bin();
        c.arg(cmd);
        if cmd == "run" {
            c.arg("--out").arg(&out);
        } else {
            c.arg(concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/worlds/paper-fig2.toml"
            ));
        }
        let o = c
            .args(["--set", "vehicle.body_size[0]=1e200"])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{cmd}: {err}");
        assert!(err.contains("vehicle.body_size[0]"), "{cmd}: {err}");
        assert!(!err.contains("panicked"), "{cmd}: {err}");
    }
    assert!(!out.exists());
}

/// Every numeric field of the built-in world (with one push, so that its fields exist), and
/// the optional ones a file may add.
fn numeric_fields() -> (World, Vec<(String, bool)>) {
    let w = set(
        &World::default_world(),
        &["disturbances.pushes=[{t_s = 1.0, duration_s = 0.1, force_n = [0.0, 0.0, 0.0]}]"],
    )
    .unwrap();
    let mut out = Vec::new();
    fn walk(v: &toml::Value, path: String, out: &mut Vec<(String, bool)>) {
        match v {
            toml::Value::Float(_) => out.push((path, false)),
            toml::Value::Integer(_) => out.push((path, true)),
            toml::Value::Table(t) => {
                for (k, v) in t {
                    let p = if path.is_empty() {
                        k.clone()
                    } else {
                        format!("{path}.{k}")
                    };
                    walk(v, p, out);
                }
            }
            toml::Value::Array(a) => {
                for (i, v) in a.iter().enumerate() {
                    walk(v, format!("{path}[{i}]"), out);
                }
            }
            _ => {}
        }
    }
    walk(
        &toml::Value::try_from(&w.spec).unwrap(),
        String::new(),
        &mut out,
    );
    for p in [
        "plant_vehicle.mass_quadrotor",
        "plant_vehicle.mass_load",
        "plant_vehicle.pulley_inertia",
        "plant_vehicle.pulley_radius",
        "gate.max_step_ms",
        "mpc.bounds.tilt_rad",
        "mpc.bounds.body_rate_radps",
    ] {
        out.push((p.to_string(), false));
    }
    (w, out)
}

/// A number as a `--set` value: TOML's `nan` and `inf`, a whole number for an integer field.
fn toml_number(v: f64, integer: bool) -> String {
    if v.is_nan() {
        "nan".into()
    } else if v.is_infinite() {
        if v > 0.0 { "inf" } else { "-inf" }.into()
    } else if integer && v.fract() == 0.0 && v.abs() < 9e18 {
        format!("{}", v as i64)
    } else {
        format!("{v:?}")
    }
}

fn value() -> impl Strategy<Value = f64> {
    prop_oneof![
        proptest::num::f64::ANY,
        prop::sample::select(vec![
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            0.0,
            -0.0,
            1e200,
            -1e200,
            1e308,
            1e-300,
            5e-324,
            f64::MAX,
            f64::MIN_POSITIVE,
            1e4,
            -1e4,
        ]),
        -1e5..1e5f64,
        -3.0..3.0f64,
        (0u32..2000).prop_map(f64::from),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(600))]

    /// Any value in any numeric field: refused with a message that names the field, or a
    /// world whose true shapes build and whose start clearance is queried without a panic.
    #[test]
    fn every_numeric_field_is_refused_by_name_or_safe_for_parry(
        picks in prop::collection::vec((any::<prop::sample::Index>(), value()), 1..4)
    ) {
        let (base, fields) = numeric_fields();
        let chosen: Vec<(String, String)> = picks
            .iter()
            .map(|(i, v)| {
                let (p, integer) = &fields[i.index(fields.len())];
                (p.clone(), format!("{p}={}", toml_number(*v, *integer)))
            })
            .collect();
        let sets: Vec<String> = chosen.iter().map(|c| c.1.clone()).collect();
        let outcome = std::panic::catch_unwind(|| match base.with_overrides(&sets) {
            Err(e) => {
                let field = e.field.trim_start_matches("--set ");
                let named = chosen.iter().any(|(p, _)| {
                    p.starts_with(field) || e.message.contains(p.as_str())
                });
                // a start or goal that meets a plate: the clearance query ran and said so
                let clearance = e.message.contains("inside");
                Err((named || clearance, e.to_string()))
            }
            Ok(w) => {
                let _audit = quadpulley::sim::audit::Audit::new(&w);
                if let Some(c) = quadpulley::ocp::collision::Collision::from_world(&w) {
                    let d = c.distances(0.0, &w.spec.initial.state());
                    assert!(d.iter().all(|x| !x.is_nan()), "{d:?}");
                }
                w.check_start_clear("").unwrap();
                Ok(())
            }
        });
        match outcome {
            Err(_) => prop_assert!(false, "panicked with {sets:?}"),
            Ok(Err((named, msg))) => {
                prop_assert!(named, "{sets:?}: the refusal names none of them: {msg}");
                prop_assert!(rust_word(&msg).is_none(), "{sets:?}: {msg}");
            }
            Ok(Ok(())) => {}
        }
    }
}

#[test]
fn bad_set_values_are_said_in_the_users_words() {
    let w = World::default_world();
    // (override, words the message must hold)
    let cases = [
        ("mpc=1", "must be a table"),
        ("obstacles=1", "must be a table"),
        ("obstacles.plates[0]=1", "must be a table"),
        ("mpc.converged=5", "must be a table"),
        ("obstacles.plates=1", "must be an array"),
        ("mpc.stage_weights=\"x\"", "must be an array"),
        ("vehicle.body_size=1", "must be an array"),
        ("vehicle.body_size=[1.0]", "an array of 3 values"),
        (
            "vehicle.inertia=[1.0, 2.0, 3.0, 4.0]",
            "more than this array takes",
        ),
        ("mpc.horizon=\"a\"", "a whole number >= 0"),
        ("mpc.horizon=-1", "a whole number >= 0"),
        ("mpc.horizon=1.5", "a whole number >= 0"),
        ("mpc.converged.max_iterations=-3", "a whole number >= 0"),
        ("simulation.seed=-1", "a whole number >= 0"),
        ("simulation.seed=\"s\"", "a whole number >= 0"),
        ("gate.max_qp_failures=2.5", "a whole number >= 0"),
        ("sensor.delay_steps=-1", "a whole number >= 0"),
        ("mpc.dt=\"fast\"", "must be a number"),
        ("mpc.dt=true", "must be a number"),
        ("mpc.dt=[1.0]", "must be a number"),
        ("vehicle.body_size[0]=\"x\"", "must be a number"),
        ("plant_vehicle.mass_load=\"heavy\"", "must be a number"),
        ("mpc.dt=1e400", "out of range"),
        ("mpc.obstacle_method=1", "one of `potential`, `constraints`"),
        (
            "mpc.obstacle_method=walls",
            "one of `potential`, `constraints`",
        ),
        (
            "mpc.obstacle_method={a = 1}",
            "one of `potential`, `constraints`",
        ),
        ("mpc.mode=7", "`rti`, `converged`"),
        ("mpc.qp=[1]", "`clarabel` or `riccati`"),
        ("simulation.plant=2", "`model` or `rapier`"),
        ("obstacles.plates[0].normal=3", "`x`, `y`, `z`"),
        ("mpc.u_des=3", "\"hover\", \"paper\" or five numbers"),
        ("gate.fail_on_slack=1", "true or false"),
        ("mpc.parallel_sensitivities=\"yes\"", "true or false"),
        ("name=1", "must be a string"),
        (
            "disturbances.pushes=[{t_s = 1.0}]",
            "needs the field `duration_s`",
        ),
        (
            "plant_vehicle.attachment_offset={x = 1}",
            "must be an array",
        ),
    ];
    for (s, words) in cases {
        let e = set(&w, &[s]).unwrap_err();
        let msg = e.to_string();
        let path = s.split_once('=').unwrap().0;
        assert!(msg.contains(path), "{s}: {msg}");
        assert!(msg.contains(words), "{s}: expected `{words}` in {msg}");
        assert_eq!(rust_word(&msg), None, "{s}: {msg}");
    }
    // the same in a world file, located by line
    for (text, field, line, words) in [
        (
            "name = \"t\"\n[mpc]\nobstacle_method = 1\n",
            "mpc.obstacle_method",
            3,
            "one of",
        ),
        (
            "name = \"t\"\n[mpc]\nhorizon = 2.5\n",
            "mpc.horizon",
            3,
            "a whole number",
        ),
        ("name = \"t\"\nmpc = 1\n", "mpc", 2, "must be a table"),
        (
            "name = \"t\"\n[mpc]\ndt = 1e400\n",
            "mpc.dt",
            3,
            "out of range",
        ),
        (
            "name = \"t\"\n[[obstacles.plates]]\nname = \"a\"\nnormal = 3\n",
            "obstacles.plates[0].normal",
            4,
            "`x`, `y`, `z`",
        ),
    ] {
        let e = World::from_str(text, "t.toml").unwrap_err();
        assert_eq!((e.field.as_str(), e.line), (field, Some(line)), "{e}");
        assert!(e.message.contains(words), "{e}");
        assert_eq!(rust_word(&e.to_string()), None, "{e}");
    }
}

#[test]
fn a_duplicate_key_is_named_with_its_line() {
    let e = World::from_str(
        "name = \"t\"\n[mpc]\nhorizon = 10\nhorizon = 20\n",
        "t.toml",
    )
    .unwrap_err();
    assert_eq!((e.field.as_str(), e.line), ("mpc.horizon", Some(4)), "{e}");
    assert!(e.message.contains("twice"), "{e}");
    let e = World::from_str(
        "name = \"t\"\n[[obstacles.plates]]\nname = \"a\"\n[[obstacles.plates]]\nname = \"b\"\nname = \"c\"\n",
        "t.toml",
    )
    .unwrap_err();
    assert_eq!(
        (e.field.as_str(), e.line),
        ("obstacles.plates[1].name", Some(6)),
        "{e}"
    );
}

#[test]
fn caps_are_checked_before_any_work_naming_the_field() {
    let w = World::default_world();
    let e = set(&w, &["mpc.converged.max_iterations=9223372036854775807"]).unwrap_err();
    assert_eq!(e.field, "mpc.converged.max_iterations", "{e}");
    assert!(e.message.contains("at most 1000"), "{e}");
    assert!(set(&w, &["mpc.converged.max_iterations=1000"]).is_ok());
    // 10,000 plates far from the path: refused by count
    let mut text = String::from("name = \"many\"\n");
    for i in 0..10_000 {
        text += &format!(
            "[[obstacles.plates]]\nname = \"p{i}\"\nnormal = \"z\"\nat = 50.0\nx = [0.0, 1.0]\ny = [0.0, 1.0]\n"
        );
    }
    let e = World::from_str(&text, "many.toml").unwrap_err();
    assert_eq!(e.field, "obstacles.plates", "{e}");
    assert!(e.message.contains("at most 256"), "{e}");
}

#[test]
fn input_files_are_read_through_a_bounded_reader() {
    use quadpulley::world::{MAX_INPUT_BYTES, read_input};
    // a device is refused without reading it
    let e = read_input(Path::new("/dev/zero")).unwrap_err();
    assert!(e.message.contains("not a regular file"), "{e}");
    // a valid world padded beyond the cap with comments is refused by size
    let dir = tmp("big-input");
    std::fs::create_dir_all(&dir).unwrap();
    let big = dir.join("big.toml");
    let mut text = String::from("name = \"big\"\n");
    while (text.len() as u64) <= MAX_INPUT_BYTES {
        text += &format!("# {}\n", "x".repeat(1000));
    }
    std::fs::write(&big, &text).unwrap();
    for e in [
        World::from_path(&big).unwrap_err(),
        quadpulley::sweep::plan_file(&big).unwrap_err(),
        quadpulley::sweep::falsify::load(&big, &[]).err().unwrap(),
        World::from_path(Path::new("/dev/zero")).unwrap_err(),
    ] {
        assert_eq!(e.field, "<file>", "{e}");
        assert!(
            e.message.contains("4 MiB") || e.message.contains("not a regular file"),
            "{e}"
        );
    }
    // the binary's `check` reads through it too
    for f in [Path::new("/dev/zero"), big.as_path()] {
        let o = bin().arg("check").arg(f).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{err}");
        assert!(err.contains("<file>"), "{err}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn reasons_name_the_field_that_is_wrong() {
    let w = World::default_world();
    for (s, field, words) in [
        (
            "initial.load_position[0]=nan",
            "initial.load_position[0]",
            "got NaN",
        ),
        (
            "goal.load_position[2]=inf",
            "goal.load_position[2]",
            "got inf",
        ),
        (
            "initial.attitude[1]=-inf",
            "initial.attitude[1]",
            "got -inf",
        ),
        // a load at 1e308 m: out of range, not "inside" a plate
        (
            "initial.load_position[0]=1e308",
            "initial.load_position[0]",
            "[-1e4, 1e4] m",
        ),
        ("mpc.dt=1e-308", "mpc.dt", "[1e-3, 10] s"),
        (
            "obstacles.plates[0].velocity[0]=900.0",
            "obstacles.plates[0].velocity",
            "t_final",
        ),
    ] {
        let e = set(&w, &["simulation.t_final=100.0", s]).unwrap_err();
        assert_eq!(e.field, field, "{s}: {e}");
        assert!(e.message.contains(words), "{s}: {e}");
    }
    // 1e400 is out of range, not a string
    let e = set(&w, &["mpc.dt=1e400"]).unwrap_err();
    assert!(
        e.message.contains("out of range") && !e.message.contains("string"),
        "{e}"
    );
    // a line break in a value does not hide a second setting
    let e = set(&w, &["mpc.dt=0.04\nmpc.horizon=3"]).unwrap_err();
    assert_eq!(e.field, "--set mpc.dt", "{e}");
    assert!(e.message.contains("one line"), "{e}");
    // a range of 1e300 values: too many, not "no runs"
    let sweep = "name = \"t\"\nbase = \"builtin\"\n[[parameters]]\npath = \"disturbances.wind_force_n[0]\"\nrange = {start = 0.0, stop = 1.0, step = 1e-300}\n";
    let e = quadpulley::sweep::plan_str(sweep, "t.toml", Path::new(".")).unwrap_err();
    assert_eq!(e.field, "parameters[0].range", "{e}");
    assert!(e.message.contains("more than one plan holds"), "{e}");
    // margin: a non-finite --hi is named as the flag, not as a --set never given
    for flag in ["--hi", "--lo", "--tol"] {
        let mut c = bin();
        c.args([
            "margin",
            "--path",
            "disturbances.wind_force_n[1]",
            "--hi",
            "1.0",
        ]);
        let o = if flag == "--hi" {
            bin()
                .args([
                    "margin",
                    "--path",
                    "disturbances.wind_force_n[1]",
                    "--hi",
                    "nan",
                ])
                .output()
                .unwrap()
        } else {
            c.args([flag, "inf"]).output().unwrap()
        };
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{err}");
        assert!(
            err.contains(flag) && !err.contains("--set"),
            "{flag}: {err}"
        );
    }
}

#[test]
fn every_shipped_world_and_fixture_is_inside_the_ranges() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut n = 0;
    for dir in ["worlds", "tests/fixtures"] {
        for e in std::fs::read_dir(root.join(dir)).unwrap() {
            let p = e.unwrap().path();
            let name = p.file_name().unwrap().to_string_lossy().to_string();
            if p.extension().is_none_or(|x| x != "toml") || name.starts_with("bad-") {
                continue;
            }
            let text = std::fs::read_to_string(&p).unwrap();
            if quadpulley::sweep::is_sweep(&text) {
                continue;
            }
            World::from_path(&p).unwrap_or_else(|e| panic!("{e}"));
            n += 1;
        }
    }
    assert!(n >= 15, "{n} worlds");
}
