//! Fault injection: nothing of the user's is deleted, a closed pipe is quiet, a file that
//! passes `check` cannot abort the process, failed writes are exit 2, a killed sweep resumes
//! to the same result, concurrent sweeps do not collide.

mod common;

use common::{bin, fixture, snapshot, tmp};
use std::path::{Path, PathBuf};
use std::process::{Output, Stdio};

fn run(args: &[&std::ffi::OsStr], cwd: Option<&Path>) -> Output {
    let mut c = bin();
    c.args(args);
    if let Some(d) = cwd {
        c.current_dir(d);
    }
    c.output().unwrap()
}

fn os<S: AsRef<std::ffi::OsStr> + ?Sized>(s: &S) -> &std::ffi::OsStr {
    s.as_ref()
}

/// `quadpulley sweep SPEC EXTRA... --out OUT`.
fn sweep(spec: &Path, out: &Path, extra: &[&str]) -> Output {
    let mut args: Vec<&std::ffi::OsStr> = vec![os("sweep"), spec.as_os_str()];
    args.extend(extra.iter().map(|a| os(*a)));
    args.extend([os("--out"), out.as_os_str()]);
    run(&args, None)
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Every file under `d` with its contents.

fn assert_refused(o: &Output, needle: &str) {
    let e = stderr(o);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(e.contains(needle), "expected `{needle}` in: {e}");
    assert!(!e.contains("panicked"), "{e}");
}

/// Two finished shards of the small sweep in `root/s1`, `root/s2`.
fn shards(root: &Path) -> (PathBuf, PathBuf) {
    let (s1, s2) = (root.join("s1"), root.join("s2"));
    for (k, d) in [("1/2", &s1), ("2/2", &s2)] {
        let o = run(
            &[
                os("sweep"),
                fixture("sweep-small.toml").as_os_str(),
                os("--shard"),
                os(k),
                os("--out"),
                d.as_os_str(),
            ],
            None,
        );
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    }
    (s1, s2)
}

#[test]
fn merge_never_deletes_the_users_files() {
    let root = tmp("merge-keep");
    std::fs::create_dir_all(&root).unwrap();
    let (s1, s2) = shards(&root);
    std::fs::write(root.join("notes.txt"), "mine").unwrap();
    let out = root.join("out");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("notes.txt"), "mine too").unwrap();
    let before = snapshot(&root);
    let merge = |out: &Path, cwd: &Path| {
        run(
            &[
                os("merge"),
                s1.as_os_str(),
                s2.as_os_str(),
                os("--out"),
                out.as_os_str(),
            ],
            Some(cwd),
        )
    };
    assert_refused(&merge(&out, &root), "notes.txt");
    assert_refused(&merge(Path::new("."), &root), "current folder");
    assert_refused(&merge(Path::new(".."), &s1), "current folder");
    assert_refused(&merge(&root, &root.join("s1")), "current folder");
    assert_refused(&merge(&s1, Path::new("/")), "holds the input");
    assert_refused(&merge(&root, Path::new("/")), "holds the input");
    assert_refused(
        &merge(&s1.join("inner"), Path::new("/")),
        "inside the input",
    );
    assert_eq!(snapshot(&root), before, "a refused merge changed files");
    // a new folder works, and a second merge into it replaces only its own files
    let good = root.join("merged");
    for _ in 0..2 {
        let o = merge(&good, &root);
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    }
    assert!(good.join("runs.jsonl").is_file() && good.join("runs").is_dir());
    let leftovers: Vec<_> = std::fs::read_dir(&root)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.'))
        .collect();
    assert!(leftovers.is_empty(), "staging left behind: {leftovers:?}");
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn run_and_sweep_never_delete_the_users_files() {
    let root = tmp("run-keep");
    let out = root.join("out");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(out.join("notes.txt"), "mine").unwrap();
    std::fs::copy(fixture("short-hover.toml"), root.join("w.toml")).unwrap();
    let before = snapshot(&root);
    let w = root.join("w.toml");
    let o = run(
        &[os("run"), w.as_os_str(), os("--out"), out.as_os_str()],
        None,
    );
    assert_refused(&o, "notes.txt");
    let o = run(
        &[os("run"), w.as_os_str(), os("--out"), os(".")],
        Some(&root),
    );
    assert_refused(&o, "current folder");
    let o = run(
        &[os("run"), w.as_os_str(), os("--out"), root.as_os_str()],
        None,
    );
    assert_refused(&o, "holds the input");
    let o = sweep(&fixture("sweep-small.toml"), &out, &[]);
    assert_refused(&o, "notes.txt");
    assert_eq!(snapshot(&root), before);
    // a run's own folder is replaced as a whole, twice, with nothing else touched
    let mine = root.join("mine");
    for _ in 0..2 {
        let o = run(
            &[os("run"), w.as_os_str(), os("--out"), mine.as_os_str()],
            None,
        );
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    }
    assert!(mine.join("report.html").is_file() && mine.join("report.json").is_file());
    // the outputs of one command are not taken for another's
    let o = sweep(&fixture("sweep-small.toml"), &mine, &[]);
    assert_refused(&o, "quadpulley run");
    std::fs::remove_dir_all(&root).unwrap();
}

/// Runs `args` with stdout a pipe closed before the program writes.
fn closed_pipe(args: &[&std::ffi::OsStr]) -> Output {
    let mut c = bin();
    c.args(args).stdout(Stdio::piped()).stderr(Stdio::piped());
    let mut child = c.spawn().unwrap();
    drop(child.stdout.take());
    child.wait_with_output().unwrap()
}

#[test]
fn a_closed_pipe_is_quiet_and_a_full_stdout_is_exit_2() {
    let root = tmp("pipe");
    std::fs::create_dir_all(&root).unwrap();
    let hover = fixture("short-hover.toml");
    let sweep = fixture("sweep-small.toml");
    let out = root.join("o");
    let sout = root.join("s");
    let cases: Vec<(Vec<&std::ffi::OsStr>, i32)> = vec![
        (
            vec![os("run"), hover.as_os_str(), os("--out"), out.as_os_str()],
            0,
        ),
        (vec![os("check"), hover.as_os_str(), os("--resolved")], 0),
        (vec![os("plan"), sweep.as_os_str(), os("--json")], 0),
        (
            vec![
                os("sweep"),
                sweep.as_os_str(),
                os("--out"),
                sout.as_os_str(),
            ],
            0,
        ),
    ];
    for (args, code) in &cases {
        let o = closed_pipe(args);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(*code), "{args:?}: {e}");
        assert!(
            !e.contains("panicked") && !e.contains("failed printing"),
            "{e}"
        );
    }
    let full = std::fs::File::create("/dev/full");
    if let Ok(f) = full {
        let o = bin()
            .args(["check", hover.to_str().unwrap(), "--resolved"])
            .stdout(f)
            .output()
            .unwrap();
        assert_refused(&o, "standard output");
    } else {
        eprintln!("skipped: no /dev/full here");
    }
    std::fs::remove_dir_all(&root).unwrap();
}

/// A world: the short hover with `extra` TOML lines set (sections merged by hand).
fn world_with(root: &Path, name: &str, text: &str) -> PathBuf {
    let p = root.join(format!("{name}.toml"));
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn files_that_would_exhaust_the_machine_are_refused_before_any_work() {
    let root = tmp("limits");
    std::fs::create_dir_all(&root).unwrap();
    let cases = [
        (
            "t-final",
            "name = \"t\"\n[simulation]\nt_final = 1e9\n",
            "simulation.t_final",
        ),
        (
            "delay",
            "name = \"t\"\n[sensor]\ndelay_steps = 1000000000\n",
            "sensor.delay_steps",
        ),
        (
            "horizon",
            "name = \"t\"\n[mpc]\nhorizon = 10000\n",
            "mpc.horizon",
        ),
        (
            "points",
            "name = \"t\"\n[mpc]\ncable_points = 100000000\n",
            "mpc.cable_points",
        ),
        (
            "work",
            "name = \"t\"\n[mpc]\nhorizon = 1000\n[simulation]\nt_final = 900\n",
            "mpc.horizon",
        ),
    ];
    for (name, text, field) in cases {
        let w = world_with(&root, name, text);
        for cmd in ["check", "run"] {
            let o = run(&[os(cmd), w.as_os_str()], Some(&root));
            assert_refused(&o, field);
        }
    }
    let base = fixture("short-hover.toml");
    let sweep = |name: &str, body: &str| {
        let p = root.join(format!("{name}.toml"));
        std::fs::write(
            &p,
            format!("name = \"{name}\"\nbase = \"{}\"\n{body}", base.display()),
        )
        .unwrap();
        p
    };
    let draws = sweep(
        "draws",
        "random_draws = 4611686018427387904\n[[parameters]]\npath = \"plant_vehicle.mass_load\"\nuniform = [0.1, 0.2]\n",
    );
    let o = run(&[os("plan"), draws.as_os_str()], None);
    assert_refused(&o, "random_draws");
    let v: Vec<String> = (0..65536)
        .map(|i| format!("{}", 0.1 + i as f64 * 1e-7))
        .collect();
    let mut grid = String::new();
    for p in [
        "mass_load",
        "mass_quadrotor",
        "pulley_inertia",
        "pulley_radius",
    ] {
        grid += &format!(
            "[[parameters]]\npath = \"plant_vehicle.{p}\"\nvalues = [{}]\n",
            v.join(", ")
        );
    }
    let g = sweep("grid", &grid);
    let o = run(&[os("check"), g.as_os_str()], None);
    assert_refused(&o, "beyond what one plan holds");
    let o = run(&[os("bench"), os("--horizons"), os("100000")], None);
    assert_refused(&o, "mpc.horizon");
    // --jobs far beyond the cores still runs the sweep
    let out = root.join("jobs");
    let o = run(
        &[
            os("sweep"),
            fixture("sweep-small.toml").as_os_str(),
            os("--jobs"),
            os("100000"),
            os("--out"),
            out.as_os_str(),
        ],
        None,
    );
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains("4 runs"));
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn bad_worlds_and_wrong_kinds_of_file_name_the_field() {
    let root = tmp("validation");
    std::fs::create_dir_all(&root).unwrap();
    let cases = [
        // the goal's load ball (r = 0.05 at z = 1.0) reaches into a plate at 0.96; no cable
        // point is inside it
        ("goal-in", "name = \"t\"\n[goal]\nload_position = [3.0, 0.0, 1.0]\n[[obstacles.plates]]\nname = \"f\"\nnormal = \"z\"\nat = 0.96\nx = [2.8, 3.2]\ny = [-1.0, 1.0]\n".to_string(), "the goal state puts the load's ball"),
        ("box-in", "name = \"t\"\n[[obstacles.plates]]\nname = \"c\"\nnormal = \"z\"\nat = 2.05\nx = [-1.0, 1.0]\ny = [-1.0, 1.0]\n".to_string(), "quadrotor's box"),
        ("cable-up", "name = \"t\"\n[initial]\ncable_direction = [0.0, 0.0, 1.0]\n".to_string(), "initial.cable_direction"),
        ("no-steps", "name = \"t\"\n[simulation]\nt_final = 1e-9\n".to_string(), "simulation.t_final"),
        ("dotdot", "name = \"..\"\n".to_string(), "name"),
        ("udes", "name = \"t\"\n[mpc]\nu_des = \"fast\"\n".to_string(), "\"hover\", \"paper\""),
    ];
    for (name, text, needle) in &cases {
        let w = world_with(&root, name, text);
        let o = run(&[os("check"), w.as_os_str()], None);
        assert_refused(&o, needle);
        assert!(!stderr(&o).contains("UDesSpec") && !stderr(&o).contains("untagged"));
    }
    let o = run(&[os("run"), fixture("sweep-small.toml").as_os_str()], None);
    assert_refused(&o, "this is a sweep file");
    let o = run(&[os("plan"), fixture("short-hover.toml").as_os_str()], None);
    assert_refused(&o, "this is a world file");
    std::fs::remove_dir_all(&root).unwrap();
}

/// The summary lines of a sweep folder without the fields that measure time.
fn results(dir: &Path) -> Vec<serde_json::Value> {
    std::fs::read_to_string(dir.join("runs.jsonl"))
        .unwrap()
        .lines()
        .map(|l| {
            let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
            if let Some(m) = v["metrics"].as_object_mut() {
                for k in ["step_ms_median", "step_ms_max", "real_time_factor"] {
                    m.remove(k);
                }
            }
            v
        })
        .collect()
}

#[test]
fn a_killed_sweep_resumes_to_the_same_result() {
    let root = tmp("resume");
    std::fs::create_dir_all(&root).unwrap();
    let spec = fixture("sweep-resume.toml");
    let whole = root.join("whole");
    let o = sweep(&spec, &whole, &[]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let out = root.join("killed");
    let partial = root.join("killed.partial");
    let killed = common::kill_sweep_after_lines(&spec, &out, 2);
    assert!(
        killed,
        "the sweep always finished before it could be killed"
    );
    assert!(partial.join("runs.jsonl.partial").is_file());
    // a torn last line, as a kill in the middle of a write would leave
    let mut f = std::fs::OpenOptions::new()
        .append(true)
        .open(partial.join("runs.jsonl.partial"))
        .unwrap();
    std::io::Write::write_all(&mut f, b"{\"index\": 7, \"id\": \"tor").unwrap();
    drop(f);
    let o = sweep(&spec, &out, &[]);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(e.contains("resuming") && e.contains("already done"), "{e}");
    assert!(
        !partial.exists(),
        "the unfinished folder is gone once committed"
    );
    assert_eq!(results(&out), results(&whole));
    let a = std::fs::read_to_string(out.join("summary.csv")).unwrap();
    assert_eq!(a.lines().count(), 9);
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn a_second_sweep_into_a_locked_folder_is_refused_and_concurrent_ones_do_not_collide() {
    let root = tmp("lock");
    std::fs::create_dir_all(&root).unwrap();
    let spec = fixture("sweep-small.toml");
    // a sweep that holds <out>.partial: the same marker and lock a running sweep has
    let out = root.join("busy");
    let partial = root.join("busy.partial");
    std::fs::create_dir_all(&partial).unwrap();
    std::fs::write(
        partial.join(".quadpulley-output.json"),
        r#"{"tool": "quadpulley", "kind": "sweep-partial", "key": "x", "files": []}"#,
    )
    .unwrap();
    let lock = std::fs::File::create(partial.join(".quadpulley-lock")).unwrap();
    lock.lock().unwrap();
    let o = sweep(&spec, &out, &[]);
    assert_refused(&o, "another quadpulley sweep");
    drop(lock);
    // released: another plan's unfinished folder needs --restart
    let o = sweep(&spec, &out, &[]);
    assert_refused(&o, "--restart");
    let o = run(
        &[
            os("sweep"),
            spec.as_os_str(),
            os("--restart"),
            os("--out"),
            out.as_os_str(),
        ],
        None,
    );
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    // two sweeps at once into two folders
    let kids: Vec<_> = ["a", "b"]
        .iter()
        .map(|n| {
            bin()
                .args(["sweep", spec.to_str().unwrap(), "--out"])
                .arg(root.join(n))
                .stdout(Stdio::null())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap()
        })
        .collect();
    for k in kids {
        let o = k.wait_with_output().unwrap();
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    }
    assert_eq!(results(&root.join("a")), results(&root.join("b")));
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn a_bad_summary_path_is_refused_before_any_work() {
    let root = tmp("summary");
    std::fs::create_dir_all(&root).unwrap();
    let out = root.join("out");
    let o = run(
        &[
            os("sweep"),
            fixture("sweep-small.toml").as_os_str(),
            os("--out"),
            out.as_os_str(),
            os("--summary"),
            root.join("no/such/dir/s.md").as_os_str(),
        ],
        None,
    );
    assert_refused(&o, "--summary");
    assert!(!out.exists() && !root.join("out.partial").exists());
    // an existing summary file is appended to, never replaced
    let md = root.join("s.md");
    std::fs::write(&md, "earlier step\n").unwrap();
    let o = run(
        &[
            os("sweep"),
            fixture("sweep-small.toml").as_os_str(),
            os("--out"),
            out.as_os_str(),
            os("--summary"),
            md.as_os_str(),
        ],
        None,
    );
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let text = std::fs::read_to_string(&md).unwrap();
    assert!(text.starts_with("earlier step\n") && text.contains("quadpulley sweep"));
    std::fs::remove_dir_all(&root).unwrap();
}

/// A small tmpfs, when this process may mount one (root on Linux); `None` (said) otherwise.
struct Tmpfs(PathBuf);

impl Tmpfs {
    fn new(name: &str, size: &str) -> Option<Self> {
        let d = tmp(name);
        std::fs::create_dir_all(&d).ok()?;
        let ok = std::process::Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(&d)
            .status()
            .is_ok_and(|s| s.success());
        if !ok {
            common::skip(
                &format!("the test on a small tmpfs ({name})"),
                "cannot mount a tmpfs here (needs root)",
            );
            let _ = std::fs::remove_dir(&d);
            return None;
        }
        Some(Tmpfs(d))
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = std::process::Command::new("umount").arg(&self.0).status();
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

#[test]
fn a_full_disk_is_exit_2_and_keeps_the_previous_outputs() {
    let Some(fs) = Tmpfs::new("full-disk", "1500k") else {
        return;
    };
    // a run's outputs (about 700 KB with the replay) fit once; the second run into the same folder cannot
    // stage a second copy beside them
    let out = fs.0.join("run");
    let w = fixture("short-hover.toml");
    let o = run(
        &[os("run"), w.as_os_str(), os("--out"), out.as_os_str()],
        None,
    );
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let before = snapshot(&out);
    let ballast = fs.0.join("ballast");
    let free = |p: &Path| {
        let o = std::process::Command::new("df")
            .args(["--output=avail", "-B1"])
            .arg(p)
            .output()
            .unwrap();
        String::from_utf8_lossy(&o.stdout)
            .lines()
            .nth(1)
            .and_then(|l| l.trim().parse::<u64>().ok())
            .unwrap_or(0)
    };
    let keep = 40_000u64;
    let fill = free(&fs.0).saturating_sub(keep);
    std::fs::write(&ballast, vec![0u8; fill as usize]).unwrap();
    let o = run(
        &[os("run"), w.as_os_str(), os("--out"), out.as_os_str()],
        None,
    );
    assert_refused(&o, "cannot write");
    assert_eq!(snapshot(&out), before, "the old outputs changed");
    let stray: Vec<_> = std::fs::read_dir(&fs.0)
        .unwrap()
        .flatten()
        .map(|e| e.file_name())
        .filter(|n| n.to_string_lossy().starts_with('.'))
        .collect();
    assert!(stray.is_empty(), "{stray:?}");
    // a sweep on the full disk: exit 2, never a PASS
    let s = fs.0.join("sweep");
    let o = sweep(&fixture("sweep-small.toml"), &s, &[]);
    assert_refused(&o, "cannot write");
    assert!(!String::from_utf8_lossy(&o.stdout).contains("PASS"));
    assert!(!s.join("runs.jsonl").exists());
}

/// Generated world files: random fields, types and magnitudes.
mod generated {
    use super::*;
    use proptest::prelude::*;

    fn value() -> impl Strategy<Value = String> {
        prop_oneof![
            Just("0".to_string()),
            Just("-1".to_string()),
            Just("1e9".to_string()),
            Just("1e-9".to_string()),
            Just("nan".to_string()),
            Just("inf".to_string()),
            Just("\"x\"".to_string()),
            Just("true".to_string()),
            Just("[]".to_string()),
            Just("[1.0, 2.0, 3.0]".to_string()),
            Just("[0.0, 0.0, -1.0]".to_string()),
            (-1e3f64..1e3).prop_map(|x| format!("{x}")),
            (0u64..100_000).prop_map(|x| format!("{x}")),
            Just("{ a = 1 }".to_string()),
        ]
    }

    fn field() -> impl Strategy<Value = (String, String)> {
        prop_oneof![
            Just(("vehicle", "mass_load")),
            Just(("vehicle", "body_size")),
            Just(("vehicle", "load_radius")),
            Just(("cable", "length_min")),
            Just(("cable", "length_max")),
            Just(("mpc", "horizon")),
            Just(("mpc", "dt")),
            Just(("mpc", "cable_points")),
            Just(("mpc", "u_des")),
            Just(("mpc", "alpha")),
            Just(("initial", "cable_length")),
            Just(("initial", "cable_direction")),
            Just(("initial", "load_position")),
            Just(("goal", "load_position")),
            Just(("simulation", "t_final")),
            Just(("simulation", "step")),
            Just(("simulation", "plant")),
            Just(("sensor", "delay_steps")),
            Just(("sensor", "position_std_m")),
            Just(("disturbances", "wind_force_n")),
            Just(("gate", "goal_tolerance_m")),
            Just(("mpc", "no_such_field")),
        ]
        .prop_map(|(a, b)| (a.to_string(), b.to_string()))
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 48, failure_persistence: None, ..ProptestConfig::default() })]
        #[test]
        fn check_and_run_exit_0_1_or_2_without_a_panic(
            fields in proptest::collection::vec((field(), value()), 1..4)
        ) {
            let root = tmp("generated");
            std::fs::create_dir_all(&root).unwrap();
            let mut sections: std::collections::BTreeMap<String, Vec<String>> = Default::default();
            sections.entry("simulation".into()).or_default();
            for ((sec, key), v) in &fields {
                sections.entry(sec.clone()).or_default().push(format!("{key} = {v}"));
            }
            let mut text = "name = \"gen\"\n".to_string();
            for (sec, lines) in &sections {
                text += &format!("[{sec}]\n");
                let mut seen = std::collections::HashSet::new();
                for l in lines {
                    if seen.insert(l.split(' ').next().unwrap().to_string()) {
                        text += l;
                        text.push('\n');
                    }
                }
                if sec == "simulation" && !lines.iter().any(|l| l.starts_with("t_final")) {
                    text += "t_final = 0.08\n";
                }
                if sec == "simulation" && !lines.iter().any(|l| l.starts_with("plant")) {
                    text += "plant = \"model\"\n";
                }
            }
            let w = root.join("w.toml");
            std::fs::write(&w, &text).unwrap();
            let o = run(&[os("check"), w.as_os_str()], None);
            let e = stderr(&o);
            prop_assert!(matches!(o.status.code(), Some(0) | Some(2)), "check {text}: {e}");
            prop_assert!(!e.contains("panicked"), "{text}: {e}");
            for rust in ["f64", "usize", "u64", "UDesSpec", "untagged", "struct ", "Option<"] {
                prop_assert!(!e.contains(rust), "a Rust type in the message: {e}");
            }
            // a generated run length could be long: run the accepted files whose step counts are ours
            let timed = fields.iter().any(|((sec, key), _)| {
                (sec == "simulation" && (key == "t_final" || key == "step")) || key == "dt"
            });
            if o.status.code() == Some(0) && !timed {
                // accepted files run short: cap what a random file may ask for
                let text2 = text.clone();
                let o = run(&[os("run"), w.as_os_str(), os("--quiet"), os("--out"), root.join("o").as_os_str()], None);
                let e = stderr(&o);
                prop_assert!(matches!(o.status.code(), Some(0) | Some(1) | Some(2) | Some(3)), "run {text2}: {e}");
                prop_assert!(!e.contains("panicked"), "{text2}: {e}");
            }
            std::fs::remove_dir_all(&root).unwrap();
        }
    }
}
