//! What ships with quadpulley besides the binary: the JSON Schemas of its files, the shell
//! completions and man page, and the CI templates of `ci/`, whose commands run here with the
//! platform's environment variables set, on a tiny sweep.

mod common;
use common::{bin, fixture, tmp};
use serde_json::Value;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn stdout_of(args: &[&str]) -> String {
    let o = bin().args(args).output().unwrap();
    assert_eq!(
        o.status.code(),
        Some(0),
        "{args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8(o.stdout).unwrap()
}

fn validator(kind: &str) -> jsonschema::Validator {
    let schema: Value = serde_json::from_str(&stdout_of(&["schema", kind])).unwrap();
    jsonschema::validator_for(&schema).unwrap()
}

/// A TOML file as JSON, as an editor's TOML language server hands it to the schema.
fn toml_as_json(path: &Path) -> Value {
    let t: toml::Value = toml::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    serde_json::to_value(t).unwrap()
}

fn tomls(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    v.sort();
    v
}

fn assert_valid(v: &jsonschema::Validator, path: &Path) {
    let doc = toml_as_json(path);
    let errors: Vec<String> = v
        .iter_errors(&doc)
        .map(|e| format!("{} at {}", e, e.instance_path()))
        .collect();
    assert!(errors.is_empty(), "{}: {errors:?}", path.display());
}

#[test]
fn every_shipped_world_sweep_and_falsification_validates_against_its_schema() {
    let (world, sweep, falsify) = (validator("world"), validator("sweep"), validator("falsify"));
    let worlds = tomls(&root().join("worlds"));
    assert!(worlds.len() > 20, "{worlds:?}");
    for p in &worlds {
        assert_valid(&world, p);
    }
    for p in tomls(&root().join("worlds/sweeps")) {
        assert_valid(&sweep, &p);
    }
    for p in tomls(&root().join("worlds/falsify")) {
        assert_valid(&falsify, &p);
    }
    // the test worlds that the parser accepts too
    for name in ["short-hover.toml", "low-tunnel-gate.toml"] {
        assert_valid(&world, &fixture(name));
    }
}

#[test]
fn the_world_schema_refuses_what_the_parser_refuses() {
    let world = validator("world");
    let base = toml_as_json(&root().join("worlds/paper-fig2.toml"));
    // an unknown field (deny_unknown_fields), a misspelled enum word, a string for a number
    let bad = [
        ("/mpc/horizn", serde_json::json!(30)),
        ("/mpc/obstacle_method", serde_json::json!("constraint")),
        ("/simulation/t_final", serde_json::json!("long")),
        ("/unknown_table", serde_json::json!({})),
    ];
    for (ptr, value) in bad {
        let mut doc = base.clone();
        let (parent, key) = ptr.rsplit_once('/').unwrap();
        let table = if parent.is_empty() {
            &mut doc
        } else {
            doc.pointer_mut(parent).unwrap()
        };
        table[key] = value;
        assert!(!world.is_valid(&doc), "{ptr} passed the schema");
        let file = tmp("bad-world.toml");
        std::fs::write(&file, toml::to_string(&doc).unwrap()).unwrap();
        let o = bin().arg("check").arg(&file).output().unwrap();
        assert_eq!(o.status.code(), Some(2), "{ptr}: the parser took it");
    }
    assert!(world.is_valid(&base));
    // the schema's defaults are the parser's
    let s: Value = serde_json::from_str(&stdout_of(&["schema", "world"])).unwrap();
    assert_eq!(s["title"], "quadpulley world");
    let mpc = &s["$defs"]["MpcSpec"]["properties"];
    assert_eq!(mpc["horizon"]["default"], 60, "{}", mpc["horizon"]);
}

#[test]
fn completions_and_man_page_cover_every_command() {
    let bash = stdout_of(&["completions", "bash"]);
    for word in [
        "quadpulley",
        "sweep",
        "merge",
        "falsify",
        "--shard-from-env",
        "schema",
    ] {
        assert!(bash.contains(word), "bash completion lacks {word}");
    }
    let zsh = stdout_of(&["completions", "zsh"]);
    assert!(zsh.starts_with("#compdef quadpulley"), "{}", &zsh[..80]);
    let o = bin().args(["completions", "tcsh"]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
    let man = stdout_of(&["man"]);
    assert!(man.contains(".TH quadpulley 1"), "{}", &man[..200]);
    for sub in ["run", "sweep", "merge", "schema", "completions"] {
        assert!(
            man.contains(&format!("quadpulley\\-{sub}(1)")),
            "man lacks {sub}"
        );
    }
}

// ---- CI templates --------------------------------------------------------------------------

fn yaml(path: &str) -> Value {
    serde_norway::from_str(&std::fs::read_to_string(root().join(path)).unwrap()).unwrap()
}

/// Replaces every `${{ KEY }}` of a GitHub expression by its value in `vars` (an unknown one
/// fails the test: the template uses an expression this runner does not model).
fn expand(s: &str, vars: &HashMap<String, String>) -> String {
    let mut out = String::new();
    let mut rest = s;
    while let Some(i) = rest.find("${{") {
        out.push_str(&rest[..i]);
        let j = rest[i..].find("}}").unwrap() + i;
        let key = rest[i + 3..j].trim();
        out.push_str(
            vars.get(key)
                .unwrap_or_else(|| panic!("unknown expression {key}")),
        );
        rest = &rest[j + 2..];
    }
    out + rest
}

fn path_with_bin() -> String {
    let dir = Path::new(env!("CARGO_BIN_EXE_quadpulley"))
        .parent()
        .unwrap();
    format!(
        "{}:{}",
        dir.display(),
        std::env::var("PATH").unwrap_or_default()
    )
}

fn shell(program: &[&str], script: &str, cwd: &Path, env: &[(String, String)]) -> i32 {
    let o = Command::new(program[0])
        .args(&program[1..])
        .arg(script)
        .current_dir(cwd)
        .env("PATH", path_with_bin())
        .envs(env.iter().map(|(k, v)| (k, v)))
        .output()
        .unwrap();
    eprintln!("{script}\n{}", String::from_utf8_lossy(&o.stderr));
    o.status.code().unwrap()
}

/// Runs ci/github/action.yml's steps as the runner does; its outputs and the sweep's exit code.
fn run_action(with: &HashMap<String, String>, ws: &Path) -> (HashMap<String, String>, i32) {
    let action = yaml("ci/github/action.yml");
    let mut vars = HashMap::new();
    for (k, spec) in action["inputs"].as_object().unwrap() {
        let v = with
            .get(k)
            .cloned()
            .or_else(|| spec["default"].as_str().map(str::to_string))
            .unwrap_or_else(|| panic!("required input {k} not given"));
        vars.insert(format!("inputs.{k}"), v);
    }
    let (summary, output) = (ws.join("step_summary.md"), ws.join("github_output"));
    let mut code = 0;
    for step in action["runs"]["steps"].as_array().unwrap() {
        if let Some(script) = step["run"].as_str() {
            assert_eq!(step["shell"], "bash");
            let mut env = vec![
                ("GITHUB_STEP_SUMMARY".into(), summary.display().to_string()),
                ("GITHUB_OUTPUT".into(), output.display().to_string()),
            ];
            for (k, v) in step["env"].as_object().into_iter().flatten() {
                env.push((k.clone(), expand(v.as_str().unwrap(), &vars)));
            }
            let bash = ["bash", "--noprofile", "--norc", "-eo", "pipefail", "-c"];
            code = shell(&bash, &expand(script, &vars), ws, &env);
        } else {
            let uses = step["uses"].as_str().unwrap();
            assert!(uses.starts_with("actions/upload-artifact@"), "{uses}");
            assert_eq!(
                step["if"], "always()",
                "the outputs are uploaded on a failure too"
            );
            let path = expand(step["with"]["path"].as_str().unwrap(), &vars);
            assert!(ws.join(path).join("junit.xml").is_file());
        }
    }
    let outputs = std::fs::read_to_string(&output)
        .unwrap()
        .lines()
        .filter_map(|l| l.split_once('='))
        .map(|(k, v)| (format!("steps.sweep.outputs.{k}"), v.to_string()))
        .collect();
    (outputs, code)
}

#[test]
fn the_github_workflow_and_action_run_a_sweep_with_junit_summary_and_artifact() {
    let ws = tmp("github");
    std::fs::create_dir_all(&ws).unwrap();
    let workflow = yaml("ci/github/quadpulley.yml");
    let mut outputs: HashMap<String, String> = HashMap::new();
    let mut ran_action = false;
    for step in workflow["jobs"]["sweep"]["steps"].as_array().unwrap() {
        let uses = step["uses"].as_str().unwrap_or("");
        if step["name"] == "Install quadpulley" {
            // the binary under test stands for the installed one
            assert!(
                step["run"]
                    .as_str()
                    .unwrap()
                    .contains("cargo install --locked --path .")
            );
        } else if uses == "./ci/github" {
            let mut with: HashMap<String, String> = step["with"]
                .as_object()
                .unwrap()
                .iter()
                .map(|(k, v)| (k.clone(), v.as_str().unwrap().to_string()))
                .collect();
            assert!(root().join(&with["sweep"]).is_file(), "{}", with["sweep"]);
            with.insert(
                "sweep".into(),
                fixture("sweep-small.toml").display().to_string(),
            );
            let (out, code) = run_action(&with, &ws);
            assert_eq!(code, 0);
            let id = step["id"].as_str().unwrap();
            for (k, v) in out {
                outputs.insert(k.replace("steps.sweep.", &format!("steps.{id}.")), v);
            }
            ran_action = true;
        } else if let Some(script) = step["run"].as_str() {
            let env: Vec<(String, String)> = step["env"]
                .as_object()
                .into_iter()
                .flatten()
                .map(|(k, v)| (k.clone(), expand(v.as_str().unwrap(), &outputs)))
                .collect();
            assert_eq!(
                shell(&["bash", "-e", "-c"], script, &ws, &env),
                0,
                "{script}"
            );
        } else {
            assert!(uses.starts_with("actions/checkout@"), "{uses}");
        }
    }
    assert!(ran_action);
    assert_eq!(outputs["steps.gate.outputs.exit-code"], "0");
    let summary = std::fs::read_to_string(ws.join("step_summary.md")).unwrap();
    assert!(summary.contains("PASS: 0 of 4 runs failed"), "{summary}");
    // a failing gate: the step fails with exit 1, said in the outputs, and is still uploaded
    let ws = tmp("github-fail");
    std::fs::create_dir_all(&ws).unwrap();
    let with = HashMap::from([(
        "sweep".to_string(),
        fixture("sweep-failing.toml").display().to_string(),
    )]);
    let (out, code) = run_action(&with, &ws);
    assert_eq!(code, 1);
    assert_eq!(out["steps.sweep.outputs.exit-code"], "1");
    assert!(ws.join("out/sweep/junit.xml").is_file());
}

/// Each run's ID, verdict and failed checks, in the order of `runs.jsonl`.
fn runs(dir: &Path) -> Vec<(String, String, String)> {
    std::fs::read_to_string(dir.join("runs.jsonl"))
        .unwrap()
        .lines()
        .map(|l| {
            let v: Value = serde_json::from_str(l).unwrap();
            let s = |k: &str| v[k].to_string();
            (s("id"), s("verdict"), s("failed_checks"))
        })
        .collect()
}

fn unsharded(name: &str) -> PathBuf {
    let out = tmp(name);
    let o = bin()
        .arg("sweep")
        .arg(fixture("sweep-small.toml"))
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(0));
    out
}

#[test]
fn the_gitlab_template_shards_with_parallel_and_merges_to_the_unsharded_sweep() {
    let ci = yaml("ci/gitlab/quadpulley.gitlab-ci.yml");
    let ws = tmp("gitlab");
    std::fs::create_dir_all(&ws).unwrap();
    let before = ci["default"]["before_script"].to_string();
    assert!(
        before.contains("cargo install --locked --path ."),
        "{before}"
    );
    let sweep = &ci["quadpulley-sweep"];
    let n = sweep["parallel"].as_u64().unwrap();
    assert!(n >= 2);
    let vars = |i: u64| {
        vec![
            ("CI_NODE_INDEX".to_string(), i.to_string()),
            ("CI_NODE_TOTAL".to_string(), n.to_string()),
            (
                "QUADPULLEY_SWEEP".to_string(),
                fixture("sweep-small.toml").display().to_string(),
            ),
        ]
    };
    for i in 1..=n {
        for line in sweep["script"].as_array().unwrap() {
            assert_eq!(
                shell(&["sh", "-c"], line.as_str().unwrap(), &ws, &vars(i)),
                0
            );
        }
        for p in sweep["artifacts"]["paths"].as_array().unwrap() {
            let p = p
                .as_str()
                .unwrap()
                .replace("$CI_NODE_INDEX", &i.to_string());
            assert!(ws.join(p).join("shard.json").is_file());
        }
    }
    let merge = &ci["quadpulley-merge"];
    assert_eq!(merge["needs"][0], "quadpulley-sweep");
    for line in merge["script"].as_array().unwrap() {
        assert_eq!(
            shell(&["sh", "-c"], line.as_str().unwrap(), &ws, &vars(0)),
            0
        );
    }
    let junit = merge["artifacts"]["reports"]["junit"].as_str().unwrap();
    assert!(ws.join(junit).is_file());
    let merged = ws.join(Path::new(junit).parent().unwrap());
    assert_eq!(runs(&merged), runs(&unsharded("gitlab-ref")));
}

/// The container's shell command of a Job manifest and its environment.
fn container(doc: &Value) -> (Vec<String>, Vec<(String, String)>) {
    let c = &doc["spec"]["template"]["spec"]["containers"][0];
    let mut cmd: Vec<String> = c["command"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_str().unwrap().into())
        .collect();
    cmd.extend(
        c["args"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_str().unwrap().to_string()),
    );
    let env = c["env"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| {
            (
                e["name"].as_str().unwrap().to_string(),
                e["value"].as_str().unwrap().to_string(),
            )
        })
        .collect();
    (cmd, env)
}

#[test]
fn the_kubernetes_indexed_job_shards_and_its_merge_job_gives_the_unsharded_sweep() {
    let job = yaml("ci/k8s/sweep-job.yaml");
    assert_eq!(job["spec"]["completionMode"], "Indexed");
    let n = job["spec"]["completions"].as_u64().unwrap();
    let (cmd, env) = container(&job);
    let shards: HashMap<_, _> = env.iter().cloned().collect();
    assert_eq!(
        shards["QUADPULLEY_SHARDS"],
        n.to_string(),
        "QUADPULLEY_SHARDS != completions"
    );
    let results = tmp("k8s");
    std::fs::create_dir_all(&results).unwrap();
    // the manifest's environment, the volume and the sweep file pointed at this machine
    let local = |env: &[(String, String)], i: Option<u64>| {
        let mut e: Vec<(String, String)> = env
            .iter()
            .filter(|(k, _)| k != "QUADPULLEY_RESULTS" && k != "QUADPULLEY_SWEEP")
            .cloned()
            .collect();
        e.push(("QUADPULLEY_RESULTS".into(), results.display().to_string()));
        e.push((
            "QUADPULLEY_SWEEP".into(),
            fixture("sweep-small.toml").display().to_string(),
        ));
        if let Some(i) = i {
            e.push(("JOB_COMPLETION_INDEX".into(), i.to_string()));
        }
        e
    };
    let argv: Vec<&str> = cmd[..cmd.len() - 1].iter().map(String::as_str).collect();
    for i in 0..n {
        assert_eq!(
            shell(&argv, cmd.last().unwrap(), &results, &local(&env, Some(i))),
            0
        );
        assert!(results.join(format!("shard-{i}/shard.json")).is_file());
    }
    let (cmd, env) = container(&yaml("ci/k8s/merge-job.yaml"));
    let argv: Vec<&str> = cmd[..cmd.len() - 1].iter().map(String::as_str).collect();
    assert_eq!(
        shell(&argv, cmd.last().unwrap(), &results, &local(&env, None)),
        0
    );
    assert_eq!(runs(&results.join("all")), runs(&unsharded("k8s-ref")));
}
