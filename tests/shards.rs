//! Shards as schedulers run them: each test sets the variables as Slurm (sbatch --array),
//! a Kubernetes indexed Job or GitLab's `parallel:` sets them, on the 4-run `sweep-small`.

mod common;
use common::{bin, fixture, skip, tmp};

use std::path::Path;
use std::process::Output;

/// Every variable a scheduler (or an outer job) might have left: the tests set their own.
const SCHEDULER_VARS: [&str; 14] = [
    "SLURM_ARRAY_TASK_ID",
    "SLURM_ARRAY_TASK_MIN",
    "SLURM_ARRAY_TASK_MAX",
    "SLURM_ARRAY_TASK_STEP",
    "SLURM_ARRAY_TASK_COUNT",
    "SLURM_ARRAY_JOB_ID",
    "SLURM_CPUS_PER_TASK",
    "JOB_COMPLETION_INDEX",
    "CI_NODE_INDEX",
    "CI_NODE_TOTAL",
    "QUADPULLEY_SHARDS",
    "QUADPULLEY_SHARD_BASE",
    "QUADPULLEY_SHARD_STEP",
    "QUADPULLEY",
];

/// Slurm's variables for task `id` of an array with these task IDs (as sbatch sets them: the
/// step of a list is 1).
fn slurm(id: u64, tasks: &[u64], step: u64) -> Vec<(String, String)> {
    let (lo, hi) = (tasks[0], *tasks.last().unwrap());
    [
        ("SLURM_ARRAY_JOB_ID", 1000),
        ("SLURM_ARRAY_TASK_ID", id),
        ("SLURM_ARRAY_TASK_MIN", lo),
        ("SLURM_ARRAY_TASK_MAX", hi),
        ("SLURM_ARRAY_TASK_STEP", step),
        ("SLURM_ARRAY_TASK_COUNT", tasks.len() as u64),
    ]
    .iter()
    .map(|(k, v)| (k.to_string(), v.to_string()))
    .collect()
}

fn sweep(spec: &str, out: &Path, vars: &[(String, String)], args: &[&str]) -> Output {
    let mut c = bin();
    for v in SCHEDULER_VARS {
        c.env_remove(v);
    }
    c.arg("sweep")
        .arg(fixture(spec))
        .arg("--shard-from-env")
        .args(args)
        .arg("--out")
        .arg(out)
        .envs(vars.iter().map(|(k, v)| (k, v)))
        .output()
        .unwrap()
}

fn text(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).to_string() + &String::from_utf8_lossy(&o.stderr)
}

fn ids(dir: &Path) -> Vec<String> {
    std::fs::read_to_string(dir.join("runs.jsonl"))
        .unwrap()
        .lines()
        .map(|l| {
            serde_json::from_str::<serde_json::Value>(l).unwrap()["id"]
                .as_str()
                .unwrap()
                .to_string()
        })
        .collect()
}

/// The run IDs of `--shard K/N`.
fn reference(k: usize, n: usize) -> Vec<String> {
    // one folder per call: the tests run at once
    static CALLS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let c = CALLS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let d = tmp(&format!("ref-{k}-{n}-{c}"));
    let o = bin()
        .arg("sweep")
        .arg(fixture("sweep-small.toml"))
        .arg("--shard")
        .arg(format!("{k}/{n}"))
        .arg("--out")
        .arg(&d)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(0), "{}", text(&o));
    ids(&d)
}

fn merge(dirs: &[&Path], out: &Path) -> Output {
    bin()
        .arg("merge")
        .args(dirs)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap()
}

fn ok(o: &Output) {
    assert_eq!(o.status.code(), Some(0), "{}", text(o));
}

fn refused(o: &Output, out: &Path, says: &[&str]) {
    assert_eq!(o.status.code(), Some(2), "{}", text(o));
    for s in says {
        assert!(text(o).contains(s), "{s:?} not in {}", text(o));
    }
    // before any work: no output, no unfinished folder
    assert!(!out.exists());
    assert!(!out.with_extension("partial").exists());
}

#[test]
fn contiguous_offset_and_stepped_arrays_give_the_plan_shards_and_merge() {
    let (r1, r2) = (reference(1, 2), reference(2, 2));
    // --array=0-1, --array=5-6, --array=0-2:2: the shard count from the array's own count
    for (tasks, step) in [(vec![0, 1], 1), (vec![5, 6], 1), (vec![0, 2], 2)] {
        let dirs: Vec<_> = tasks
            .iter()
            .map(|t| tmp(&format!("arr-{}-{t}", tasks[0] * 10 + step)))
            .collect();
        for (t, d) in tasks.iter().zip(&dirs) {
            let o = sweep("sweep-small.toml", d, &slurm(*t, &tasks, step), &[]);
            ok(&o);
            assert!(
                text(&o).contains(&format!("SLURM_ARRAY_TASK_ID={t}")),
                "{}",
                text(&o)
            );
        }
        assert_eq!(ids(&dirs[0]), r1, "{tasks:?}");
        assert_eq!(ids(&dirs[1]), r2, "{tasks:?}");
        let m = tmp(&format!("arr-merged-{}", tasks[0] * 10 + step));
        let o = merge(&[&dirs[0], &dirs[1]], &m);
        ok(&o);
        assert!(
            text(&o).contains("gate PASS: 0 of 4 runs failed; pass rate 100 %"),
            "{}",
            text(&o)
        );
    }
}

#[test]
fn a_resubmitted_task_runs_its_own_shard_or_is_refused() {
    let r2 = reference(2, 3);
    // sbatch --array=1 after a 0-2 array: MIN=1, COUNT=1
    let one = slurm(1, &[1], 1);
    let d = tmp("resub-bare");
    refused(
        &sweep("sweep-small.toml", &d, &one, &[]),
        &d,
        &["SLURM_ARRAY_TASK_ID=1", "--shards N"],
    );
    refused(
        &sweep("sweep-small.toml", &d, &one, &["--shards", "3"]),
        &d,
        &["QUADPULLEY_SHARD_BASE", "1 task(s)"],
    );
    // as ci/slurm/sweep.sbatch fixes them
    let mut fixed = one.clone();
    fixed.push(("QUADPULLEY_SHARDS".into(), "3".into()));
    fixed.push(("QUADPULLEY_SHARD_BASE".into(), "0".into()));
    let o = sweep("sweep-small.toml", &d, &fixed, &[]);
    ok(&o);
    assert!(
        text(&o).contains("shard 2/3 (from SLURM_ARRAY_TASK_ID=1, QUADPULLEY_SHARD_BASE=0"),
        "{}",
        text(&o)
    );
    assert_eq!(ids(&d), r2);
}

#[test]
fn a_listed_array_is_refused_with_the_mapping_unless_it_names_shards() {
    // --array=0,5
    let d = tmp("list");
    refused(
        &sweep("sweep-small.toml", &d, &slurm(5, &[0, 5], 1), &[]),
        &d,
        &["listing task IDs", "--shards N"],
    );
    refused(
        &sweep(
            "sweep-small.toml",
            &d,
            &slurm(5, &[0, 5], 1),
            &["--shards", "2"],
        ),
        &d,
        &["task 5 is no shard", "tasks 0, 1 for shards 1..2"],
    );
    // no wrap-around on a task below the start
    refused(
        &sweep("sweep-small.toml", &d, &slurm(1, &[4, 5], 1), &[]),
        &d,
        &["task 1 is no shard"],
    );
    // a list that resubmits shards: --array=1 of a fixed 2-shard plan
    let mut v = slurm(1, &[1, 3], 1);
    v.push(("QUADPULLEY_SHARD_BASE".into(), "0".into()));
    let o = sweep("sweep-small.toml", &d, &v, &["--shards", "2"]);
    ok(&o);
    assert_eq!(ids(&d), reference(2, 2));
}

#[test]
fn a_requeued_task_resumes_its_shard() {
    // a sweep killed part-way, then started again with the same variables (scontrol requeue)
    let vars = {
        let mut v = slurm(1, &[0, 1], 1);
        v.push(("SLURM_CPUS_PER_TASK".into(), "1".into()));
        v
    };
    let d = tmp("requeue");
    let partial = d.with_extension("partial");
    let mut killed = false;
    for _ in 0..5 {
        let mut c = bin();
        for v in SCHEDULER_VARS {
            c.env_remove(v);
        }
        let mut child = c
            .arg("sweep")
            .arg(fixture("sweep-resume.toml"))
            .arg("--shard-from-env")
            .arg("--out")
            .arg(&d)
            .envs(vars.iter().map(|(k, v)| (k, v)))
            .stdout(std::process::Stdio::null())
            .stderr(std::process::Stdio::null())
            .spawn()
            .unwrap();
        let t0 = std::time::Instant::now();
        let lines = partial.join("runs.jsonl.partial");
        while std::fs::read_to_string(&lines).map_or(0, |t| t.lines().count()) < 1
            && t0.elapsed().as_secs() < 60
        {
            std::thread::sleep(std::time::Duration::from_millis(2));
        }
        child.kill().unwrap();
        child.wait().unwrap();
        if !d.exists() {
            killed = true;
            break;
        }
        std::fs::remove_dir_all(&d).unwrap();
    }
    if !killed {
        skip(
            "a_requeued_task_resumes_its_shard",
            "the sweep always finished before the kill",
        );
        return;
    }
    let o = sweep("sweep-resume.toml", &d, &vars, &[]);
    ok(&o);
    let t = text(&o);
    assert!(
        t.contains("resuming") && t.contains("shard 2/2 (from SLURM_ARRAY_TASK_ID=1"),
        "{t}"
    );
    // the summary counts the runs run here, the kept ones apart; 1 job from SLURM_CPUS_PER_TASK
    let kept: usize = t
        .split("; ")
        .find_map(|p| p.strip_suffix(" kept from the interrupted sweep"))
        .expect(&t)
        .parse()
        .unwrap();
    assert!(kept >= 1 && kept < 4, "{t}");
    assert!(t.contains(&format!(": {} runs in", 4 - kept)), "{t}");
    assert!(t.contains("1 jobs)"), "{t}");
    assert_eq!(ids(&d).len(), 4);
}

#[test]
fn an_array_larger_than_the_sweep_gives_empty_shards_that_merge() {
    // --array=0-5 on 4 runs: tasks 4 and 5 have no runs and succeed
    let tasks = [0, 1, 2, 3, 4, 5];
    let dirs: Vec<_> = tasks.iter().map(|t| tmp(&format!("big-{t}"))).collect();
    for (t, d) in tasks.iter().zip(&dirs) {
        let o = sweep("sweep-small.toml", d, &slurm(*t, &tasks, 1), &[]);
        ok(&o);
        if *t >= 4 {
            assert!(text(&o).contains("no runs"), "{}", text(&o));
            assert!(ids(d).is_empty());
        }
    }
    let m = tmp("big-merged");
    let refs: Vec<&Path> = dirs.iter().map(|d| d.as_path()).collect();
    ok(&merge(&refs, &m));
    assert_eq!(ids(&m).len(), 4);
}

#[test]
fn a_shard_exits_0_and_the_merge_judges_the_gate() {
    // GitLab `parallel: 2` on a sweep whose second run fails its goal
    let gl = |i: &str| {
        vec![
            ("CI_NODE_INDEX".to_string(), i.to_string()),
            ("CI_NODE_TOTAL".to_string(), "2".to_string()),
        ]
    };
    let (s1, s2) = (tmp("gate-1"), tmp("gate-2"));
    ok(&sweep("sweep-failing.toml", &s1, &gl("1"), &[]));
    let o = sweep("sweep-failing.toml", &s2, &gl("2"), &[]);
    ok(&o);
    assert!(
        text(&o).contains("partial: the gate is decided by merge"),
        "{}",
        text(&o)
    );
    let html = std::fs::read_to_string(s2.join("report.html")).unwrap();
    assert!(html.contains("partial: the gate is decided by merge"));
    // the old behaviour on request
    let s3 = tmp("gate-3");
    let o = sweep("sweep-failing.toml", &s3, &gl("2"), &["--shard-gate"]);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    let m = tmp("gate-merged");
    let o = merge(&[&s1, &s2], &m);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    let t = text(&o);
    assert!(
        t.contains("gate FAIL: 1 of 2 runs failed; pass rate 50 %"),
        "{t}"
    );
    assert!(t.contains("failed goal"), "{t}");
}

#[test]
fn a_kubernetes_indexed_job_needs_its_count() {
    let d = tmp("k8s");
    let idx = vec![("JOB_COMPLETION_INDEX".to_string(), "1".to_string())];
    refused(
        &sweep("sweep-small.toml", &d, &idx, &[]),
        &d,
        &["JOB_COMPLETION_INDEX=1", "--shards N"],
    );
    refused(
        &sweep("sweep-small.toml", &d, &idx, &["--shards", "1"]),
        &d,
        &["shard 2/1 does not exist"],
    );
    let o = sweep("sweep-small.toml", &d, &idx, &["--shards", "2"]);
    ok(&o);
    assert!(
        text(&o).contains("shard 2/2 (from JOB_COMPLETION_INDEX=1, --shards 2)"),
        "{}",
        text(&o)
    );
    assert_eq!(ids(&d), reference(2, 2));
}

/// Runs `ci/slurm/sweep.sbatch` for each task as sbatch would (its variables, its folder), then
/// `merge.sbatch`; with `sbatch` on the machine, also submits `submit.sh` to the real Slurm.
#[test]
fn the_slurm_scripts_run_as_submitted() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("ci/slurm");
    let work = tmp("slurm-scripts");
    std::fs::create_dir_all(&work).unwrap();
    let out = work.join("out");
    let base = |script: &str| {
        let mut c = std::process::Command::new("bash");
        for v in SCHEDULER_VARS {
            c.env_remove(v);
        }
        c.arg(root.join(script))
            .current_dir(&work)
            .env("QUADPULLEY", env!("CARGO_BIN_EXE_quadpulley"))
            .env("SWEEP", fixture("sweep-small.toml"))
            .env("OUT", &out);
        c
    };
    for t in 0..3 {
        let o = base("sweep.sbatch")
            .envs(slurm(t, &[0, 1, 2], 1).iter().map(|(k, v)| (k, v)))
            .output()
            .unwrap();
        ok(&o);
    }
    // resubmitted: sbatch --array=1 ci/slurm/sweep.sbatch
    let again = out.join("shard-1");
    let before = ids(&again);
    std::fs::remove_dir_all(&again).unwrap();
    let o = base("sweep.sbatch")
        .envs(slurm(1, &[1], 1).iter().map(|(k, v)| (k, v)))
        .output()
        .unwrap();
    ok(&o);
    assert_eq!(ids(&again), before);
    let o = base("merge.sbatch").output().unwrap();
    ok(&o);
    assert_eq!(ids(&out.join("merged")).len(), 4);
    // a Slurm that answers: sbatch installed and its controller up (sinfo reaches it)
    let slurm_up = std::process::Command::new("sinfo")
        .arg("-h")
        .output()
        .is_ok_and(|o| o.status.success());
    if !slurm_up {
        skip(
            "the_slurm_scripts_run_as_submitted",
            "no Slurm controller answers on this machine (sinfo): the scripts ran under bash with Slurm's variables, not submitted",
        );
        return;
    }
    let real = work.join("real");
    let o = std::process::Command::new("bash")
        .arg(root.join("submit.sh"))
        .current_dir(&work)
        .env("QUADPULLEY", env!("CARGO_BIN_EXE_quadpulley"))
        .env("SWEEP", fixture("sweep-small.toml"))
        .env("OUT", &real)
        .output()
        .unwrap();
    ok(&o);
    let t0 = std::time::Instant::now();
    while !real.join("merged").join("runs.jsonl").is_file() && t0.elapsed().as_secs() < 300 {
        std::thread::sleep(std::time::Duration::from_millis(500));
    }
    assert_eq!(ids(&real.join("merged")).len(), 4, "{}", text(&o));
}
