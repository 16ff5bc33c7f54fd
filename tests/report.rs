//! What people see: the run's MCAP file read back with the `mcap` crate, and the run and sweep
//! pages rendered in headless Chromium (when it is installed): no console errors, the replay
//! moves the bodies, every link resolves.

mod common;

use common::{bin, fixture, tmp};
use std::path::{Path, PathBuf};

fn run_world(world: &Path, out: &Path) {
    let o = bin()
        .args(["run", "-q"])
        .arg(world)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap();
    assert!(
        matches!(o.status.code(), Some(0 | 1)),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

#[test]
fn the_mcap_file_reads_back_with_the_run_in_it() {
    let root = tmp("mcap");
    let out = root.join("run");
    let world = Path::new(env!("CARGO_MANIFEST_DIR")).join("worlds/two-tunnels.toml");
    let unix_ns = || {
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap()
            .as_nanos() as u64
    };
    let before = unix_ns();
    run_world(&world, &out);
    let after = unix_ns();
    let bytes = std::fs::read(out.join("flight.mcap")).unwrap();
    let csv = std::fs::read_to_string(out.join("trajectory.csv")).unwrap();
    let rows: Vec<Vec<String>> = csv
        .lines()
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect();
    let col = |name: &str| rows[0].iter().position(|c| c == name).unwrap();
    let mut scenes = Vec::new();
    let mut states = Vec::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let schema = m.channel.schema.as_ref().unwrap();
        assert_eq!(schema.encoding, "jsonschema");
        assert_eq!(m.channel.message_encoding, "json");
        let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
        match (m.channel.topic.as_str(), schema.name.as_str()) {
            ("/scene", "foxglove.SceneUpdate") => scenes.push((m.log_time, v)),
            ("/state", "quadpulley.State") => states.push((m.log_time, v)),
            other => panic!("unexpected channel {other:?}"),
        }
    }
    // one message per control step on each channel, at the step's simulated time after the
    // run's wall-clock start (not at 1970: a viewer shows the day of the run)
    assert_eq!(states.len(), rows.len() - 1);
    assert_eq!(scenes.len(), states.len());
    let t_first: f64 = rows[1][col("t")].parse().unwrap();
    let start = states[0].0 - (t_first * 1e9).round() as u64;
    assert!(
        (before..=after).contains(&start),
        "start {start} ns, the run between {before} and {after}"
    );
    assert_eq!(mcap_start(&bytes), start, "the metadata names the start");
    for (k, (t, s)) in states.iter().enumerate() {
        let row = &rows[k + 1];
        let tc: f64 = row[col("t")].parse().unwrap();
        assert_eq!(*t - start, (tc * 1e9).round() as u64, "step {k}");
        assert_eq!(scenes[k].0, *t, "step {k}");
        let stamp = &scenes[k].1["entities"][0]["timestamp"];
        let ns = stamp["sec"].as_u64().unwrap() * 1_000_000_000 + stamp["nsec"].as_u64().unwrap();
        assert_eq!(ns, *t, "step {k}: the entities' timestamp is the log time");
        let x: f64 = row[col("xL")].parse().unwrap();
        assert!((s["load_position_m"][0].as_f64().unwrap() - x).abs() < 1e-6);
    }
    // the scene: the plates where the world has them, the vehicle's box at the quadrotor
    let (_, mid) = &scenes[scenes.len() / 2];
    let (_, st) = &states[states.len() / 2];
    let ents = mid["entities"].as_array().unwrap();
    let plates = &ents.iter().find(|e| e["id"] == "plates").unwrap()["cubes"];
    assert_eq!(plates.as_array().unwrap().len(), 4);
    let vehicle = ents.iter().find(|e| e["id"] == "vehicle").unwrap();
    let cube = &vehicle["cubes"][0]["pose"]["position"];
    for (i, a) in ["x", "y", "z"].iter().enumerate() {
        assert_eq!(
            cube[a].as_f64(),
            st["quadrotor_position_m"][i].as_f64(),
            "{a}"
        );
    }
    let q = &vehicle["cubes"][0]["pose"]["orientation"];
    let norm: f64 = ["x", "y", "z", "w"]
        .iter()
        .map(|k| q[k].as_f64().unwrap().powi(2))
        .sum();
    assert!((norm - 1.0).abs() < 1e-9);
    let plan = &ents.iter().find(|e| e["id"] == "plan").unwrap()["lines"][0]["points"];
    assert!(plan.as_array().unwrap().len() >= 8);
    std::fs::remove_dir_all(&root).unwrap();
}

/// The Chromium binary, if installed.
fn chromium() -> Option<PathBuf> {
    [
        "/usr/bin/chromium",
        "/usr/bin/chromium-browser",
        "/usr/bin/google-chrome",
    ]
    .iter()
    .map(PathBuf::from)
    .find(|p| p.is_file())
}

/// The page's DOM after its scripts ran, and what the browser logged.
fn render(chrome: &Path, page: &Path, fragment: &str, profile: &Path) -> (String, String) {
    let url = format!("file://{}{fragment}", page.display());
    let o = std::process::Command::new(chrome)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--enable-logging=stderr",
            "--v=0",
            "--virtual-time-budget=3000",
            // narrow (headless Chromium's window is at least 500 px wide: the phone check
            // below emulates a true 390 px through the DevTools protocol)
            "--window-size=390,844",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .arg("--dump-dom")
        .arg(&url)
        .output()
        .unwrap();
    (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

/// Lines of the browser's log that report a page error.
fn page_errors(log: &str) -> Vec<&str> {
    log.lines()
        .filter(|l| l.contains("CONSOLE") || l.contains("Uncaught"))
        .filter(|l| {
            let l = l.to_ascii_lowercase();
            l.contains("error") || l.contains("uncaught")
        })
        .collect()
}

/// Every local `href` and `src` of a page resolves to a file.
fn dead_links(dom: &str, dir: &Path) -> Vec<String> {
    let mut dead = Vec::new();
    let parts = dom
        .split("href=\"")
        .skip(1)
        .chain(dom.split(" src=\"").skip(1));
    for part in parts {
        let href = part.split('"').next().unwrap_or("");
        if href.starts_with('#') || href.contains("://") || href.is_empty() {
            continue;
        }
        let path = href.split('#').next().unwrap().replace("&amp;", "&");
        if !dir.join(&path).exists() {
            dead.push(href.to_string());
        }
    }
    dead
}

#[test]
fn the_pages_render_in_chromium_and_the_replay_moves_the_bodies() {
    let Some(chrome) = chromium() else {
        common::skip(
            "the_pages_render_in_chromium_and_the_replay_moves_the_bodies",
            "Chromium is not installed (apt-get install chromium; .ci/run installs it)",
        );
        return;
    };
    let root = tmp("browser");
    let out = root.join("run");
    let world = Path::new(env!("CARGO_MANIFEST_DIR")).join("worlds/two-tunnels.toml");
    run_world(&world, &out);
    let page = out.join("report.html");
    let (dom, log) = render(&chrome, &page, "#selftest", &root.join("profile"));
    assert!(page_errors(&log).is_empty(), "{:?}", page_errors(&log));
    let attr = dom
        .split("data-selftest=\"")
        .nth(1)
        .and_then(|s| s.split('"').next())
        .unwrap_or_else(|| panic!("the replay did not run: {}", &dom[..dom.len().min(400)]))
        .replace("&quot;", "\"");
    let st: serde_json::Value = serde_json::from_str(&attr).unwrap();
    assert!(st["frames"].as_u64().unwrap() > 100, "{st}");
    assert_eq!(st["views"], 3, "side, zoom and top views: {st}");
    assert!(
        st["cursors"].as_u64().unwrap() >= 6,
        "a cursor on every plot over time: {st}"
    );
    assert_ne!(st["start"], st["middle"], "the load moved: {st}");
    assert!(st["readout"].as_str().unwrap().contains("cable"), "{st}");
    // the paper's planner cuts two-tunnels' plates with its cable: at the deepest frame the
    // readout shows the depth, never a bare "-"
    let deepest = st["deepest"].as_str().unwrap();
    assert!(deepest.contains(" mm (inside)"), "{st}");
    assert!(!deepest.contains("cable -,"), "{st}");
    // at a phone's width the page does not scroll sideways (its tables scroll in their boxes)
    assert!(
        st["page_width"].as_u64().unwrap() <= st["window_width"].as_u64().unwrap(),
        "{st}"
    );
    assert!(
        dead_links(&dom, &out).is_empty(),
        "{:?}",
        dead_links(&dom, &out)
    );
    // play moved the slider on its own (one second of virtual time, about 25 control steps)
    let played: u64 = dom
        .split("data-played=\"")
        .nth(1)
        .and_then(|s| s.split('"').next())
        .and_then(|s| s.parse().ok())
        .expect("the replay played");
    assert!(played > 5, "play advanced {played} steps");

    // a sweep page and a run page of it: no errors, every link resolves (back links included)
    let sw = root.join("sweep");
    let o = bin()
        .arg("sweep")
        .arg(fixture("sweep-small.toml"))
        .arg("--out")
        .arg(&sw)
        .output()
        .unwrap();
    assert!(matches!(o.status.code(), Some(0 | 1)));
    let (dom, log) = render(&chrome, &sw.join("report.html"), "", &root.join("profile"));
    assert!(page_errors(&log).is_empty(), "{:?}", page_errors(&log));
    assert!(dom.contains("runs/"), "the sweep page links its runs");
    assert!(dom.contains("thumb.svg"), "and shows their thumbnails");
    // the thumbnails are text-free (a 160 px image of a 1000 px figure draws its text at 3
    // px), and each one is there (the dead-link check below)
    for e in std::fs::read_dir(sw.join("runs")).unwrap().flatten() {
        let t = std::fs::read_to_string(e.path().join("thumb.svg")).unwrap();
        assert!(
            t.starts_with("<svg") && !t.contains("<text"),
            "{}",
            e.path().display()
        );
    }
    assert!(
        dead_links(&dom, &sw).is_empty(),
        "{:?}",
        dead_links(&dom, &sw)
    );
    let first = std::fs::read_dir(sw.join("runs"))
        .unwrap()
        .flatten()
        .next()
        .unwrap()
        .path();
    let (dom, log) = render(
        &chrome,
        &first.join("report.html"),
        "",
        &root.join("profile"),
    );
    assert!(page_errors(&log).is_empty(), "{:?}", page_errors(&log));
    assert!(
        dom.contains("../../report.html"),
        "a run page links back to its sweep"
    );
    assert!(
        dead_links(&dom, &first).is_empty(),
        "{:?}",
        dead_links(&dom, &first)
    );
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn a_page_error_would_be_seen() {
    // the check above is not vacuous: a page that throws is reported in the log
    let Some(chrome) = chromium() else {
        common::skip(
            "a_page_error_would_be_seen",
            "Chromium is not installed (apt-get install chromium; .ci/run installs it)",
        );
        return;
    };
    let root = tmp("browser-error");
    std::fs::create_dir_all(&root).unwrap();
    let page = root.join("bad.html");
    std::fs::write(
        &page,
        "<!DOCTYPE html><html><body><script>null.x = 1;</script></body></html>",
    )
    .unwrap();
    let (_, log) = render(&chrome, &page, "", &root.join("profile"));
    assert!(!page_errors(&log).is_empty(), "{log}");
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn the_planner_that_flew_is_named_on_the_terminal_the_page_and_in_report_json() {
    let root = tmp("planner-named");
    let world = fixture("short-hover.toml");
    let mut seen = Vec::new();
    for (sets, want) in [
        (&[][..], "the paper's (potential field), riccati QP, rti"),
        (
            &["--set", "mpc.obstacle_method=constraints"][..],
            "ours (constraints on the true shapes), riccati QP, rti",
        ),
        (
            &[
                "--set",
                "mpc.obstacle_method=constraints",
                "--set",
                "mpc.motor_time_constant_s=0.025",
            ][..],
            "ours (constraints on the true shapes), riccati QP, rti, motor lag 25.0 ms compensated",
        ),
    ] {
        let out = root.join(seen.len().to_string());
        let o = bin()
            .arg("run")
            .arg(&world)
            .args(sets)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&o.stdout).into_owned();
        // the verdict first, the planner on the next line
        assert_eq!(
            text.lines().nth(1),
            Some(format!("planner {want}").as_str()),
            "{text}"
        );
        let page = std::fs::read_to_string(out.join("report.html")).unwrap();
        let title = page
            .split("<title>")
            .nth(1)
            .unwrap()
            .split("</title>")
            .next()
            .unwrap();
        assert!(
            title.contains(&want.replace('\'', "&#39;")) || title.contains(want),
            "{title}"
        );
        assert!(
            page.contains("<p class=planner>planner: "),
            "no planner line on the page"
        );
        let rep: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap())
                .unwrap();
        assert_eq!(rep["solver"]["planner"], want);
        seen.push(title.to_string());
    }
    assert_ne!(seen[0], seen[1], "two planners, one title");
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn a_planner_that_broke_down_says_so_in_the_verdict_and_every_sweep_output() {
    // the paper's planner with a 1.2 s horizon: the plan diverges and the model is singular
    // along it from about 0.2 s on (docs/benchmark.md)
    let root = tmp("broke-down");
    std::fs::create_dir_all(&root).unwrap();
    let sweep = root.join("broken.toml");
    std::fs::write(
        &sweep,
        "name = \"broken\"\nbase = \"builtin\"\n\n[[parameters]]\npath = \"mpc.horizon\"\nvalues = [30, 60]\n\n[[parameters]]\npath = \"simulation.t_final\"\nvalues = [2.0]\n",
    )
    .unwrap();
    let out = root.join("out");
    let o = bin()
        .arg("sweep")
        .arg(&sweep)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert_eq!(
        o.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let lines: Vec<serde_json::Value> = std::fs::read_to_string(out.join("runs.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let broken: Vec<&serde_json::Value> = lines
        .iter()
        .filter(|l| l["params"].to_string().contains("30"))
        .collect();
    assert_eq!(broken.len(), 1, "{lines:?}");
    let b = broken[0];
    assert!(
        b["failed_checks"]
            .as_array()
            .unwrap()
            .iter()
            .any(|c| c == "numerics"),
        "{b}"
    );
    assert!(
        b["headline"]
            .as_str()
            .unwrap()
            .starts_with("FAIL: the planner broke down at t = "),
        "{b}"
    );
    // the healthy horizon is not blamed
    let healthy = lines
        .iter()
        .find(|l| !l["params"].to_string().contains("30"))
        .unwrap();
    assert!(
        !healthy["failed_checks"]
            .as_array()
            .unwrap()
            .iter()
            .any(|c| c == "numerics"),
        "{healthy}"
    );
    for f in ["summary.csv", "junit.xml", "report.html"] {
        let t = std::fs::read_to_string(out.join(f)).unwrap();
        assert!(t.contains("numerics"), "{f} does not name the check");
    }
    let id = b["id"].as_str().unwrap();
    let page = std::fs::read_to_string(out.join("runs").join(id).join("report.html")).unwrap();
    assert!(
        page.contains("the planner broke down"),
        "the run page's banner"
    );
    // its collisions grouped by body and plate, the events folded beneath
    let table = page
        .split("<h2>Collisions</h2>")
        .nth(1)
        .unwrap()
        .split("<details>")
        .next()
        .unwrap();
    let rep: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("runs").join(id).join("report.json")).unwrap(),
    )
    .unwrap();
    let events = rep["collisions"].as_array().unwrap();
    let mut pairs: Vec<(String, String)> = events
        .iter()
        .map(|c| (c["body"].to_string(), c["obstacle"].to_string()))
        .collect();
    pairs.sort();
    pairs.dedup();
    assert!(!events.is_empty());
    assert_eq!(table.matches("<tr>").count(), 1 + pairs.len(), "{table}");
    assert!(page.contains(&format!("every collision event ({})", events.len())));
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn clearances_read_in_mm_aligned_and_a_cable_depth_is_explained_where_it_met_the_plate() {
    let root = tmp("units");
    let out = root.join("run");
    let o = bin()
        .arg("run")
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("worlds/two-tunnels.toml"))
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout).to_string();
    let first = text.lines().next().unwrap();
    // the paper's planner cuts the second ceiling with its cable: the depth says what it is
    assert!(
        first.contains("deep at t = ")
            && first.contains("the cable's length past the plate's face"),
        "{first}"
    );
    // the detail lines: one unit (mm) and one value column
    let details: Vec<&str> = text
        .lines()
        .filter(|l| {
            [
                "  true clearance",
                "  load to quadrotor",
                "  point clearance",
                "  final load error",
            ]
            .iter()
            .any(|p| l.starts_with(p))
        })
        .collect();
    assert_eq!(details.len(), 6, "{text}");
    let column: Vec<usize> = details.iter().map(|l| l.find(" mm").unwrap()).collect();
    assert!(
        column.iter().all(|c| *c == column[0]),
        "aligned: {details:#?}"
    );
    assert!(
        !details.iter().any(|l| l.contains(" m at t")),
        "{details:#?}"
    );
    // the check lines: the messages start in one column
    let checks: Vec<usize> = text
        .lines()
        .filter(|l| l.starts_with("  [ok]") || l.starts_with("  [FAIL]"))
        .map(|l| l.len() - l[9..].trim_start().len())
        .collect();
    assert!(
        checks.len() > 5 && checks.iter().all(|c| *c == checks[0]),
        "{text}"
    );
    // the page: the depth explained, and the deepest point where the cable met the plate (its
    // lower face at z = 1.495 m), not the cable's top end 23 cm above it
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(html.contains("the length of cable past the plate's face"));
    let row = html
        .split("<tr><td class=l>cable</td><td class=l>second-ceiling</td>")
        .nth(1)
        .unwrap();
    let row = &row[..row.find("</tr>").unwrap()];
    assert!(row.contains("1.495)"), "{row}");
    assert!(!html.contains(
        "point clearance (cable points to the plate planes, inside the footprints): -0.0"
    ));
    let svg = std::fs::read_to_string(out.join("clearance.svg")).unwrap();
    assert!(svg.contains("clearance (mm)") && !svg.contains("clearance (m)"));
    std::fs::remove_dir_all(&root).unwrap();
}
/// A headless Chromium driven over the DevTools protocol, on the pipe of
/// `--remote-debugging-pipe` (it reads commands on fd 3 and writes replies on fd 4, each a
/// JSON message ended by a NUL byte). `--window-size` cannot go below 500 px in headless
/// Chromium; `Emulation.setDeviceMetricsOverride` gives a true phone's viewport.
#[cfg(target_os = "linux")]
struct Devtools {
    child: std::process::Child,
    to: std::io::PipeWriter,
    from: std::sync::mpsc::Receiver<serde_json::Value>,
    /// Events that came while waiting for a reply.
    events: Vec<serde_json::Value>,
    next_id: u64,
}

#[cfg(target_os = "linux")]
impl Devtools {
    fn start(chrome: &Path, profile: &Path) -> Self {
        use std::io::BufRead;
        use std::os::fd::AsRawFd;
        use std::os::unix::process::CommandExt;
        let (cmd_read, cmd_write) = std::io::pipe().unwrap();
        let (reply_read, reply_write) = std::io::pipe().unwrap();
        // above 4, so that dup2 onto 3 and 4 never meets its own source
        let high = |fd: i32| unsafe { libc::fcntl(fd, libc::F_DUPFD_CLOEXEC, 10) };
        let (r, w) = (high(cmd_read.as_raw_fd()), high(reply_write.as_raw_fd()));
        assert!(r >= 10 && w >= 10);
        let mut cmd = std::process::Command::new(chrome);
        cmd.args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--hide-scrollbars",
            "--remote-debugging-pipe",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null());
        // SAFETY: only async-signal-safe calls (dup2) between fork and exec
        unsafe {
            cmd.pre_exec(move || {
                if libc::dup2(r, 3) < 0 || libc::dup2(w, 4) < 0 {
                    return Err(std::io::Error::last_os_error());
                }
                Ok(())
            });
        }
        let child = cmd.spawn().unwrap();
        unsafe {
            libc::close(r);
            libc::close(w);
        }
        drop((cmd_read, reply_write));
        let (tx, from) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let mut reader = std::io::BufReader::new(reply_read);
            let mut buf = Vec::new();
            while reader.read_until(0, &mut buf).is_ok_and(|n| n > 0) {
                buf.pop_if(|b| *b == 0);
                if let Ok(v) = serde_json::from_slice(&buf)
                    && tx.send(v).is_err()
                {
                    break;
                }
                buf.clear();
            }
        });
        Devtools {
            child,
            to: cmd_write,
            from,
            events: Vec::new(),
            next_id: 1,
        }
    }

    /// Sends a command (to a page's session, or to the browser) and waits for its result.
    fn call(
        &mut self,
        session: Option<&str>,
        method: &str,
        params: serde_json::Value,
    ) -> serde_json::Value {
        use std::io::Write;
        let id = self.next_id;
        self.next_id += 1;
        let mut msg = serde_json::json!({"id": id, "method": method, "params": params});
        if let Some(s) = session {
            msg["sessionId"] = s.into();
        }
        let mut bytes = serde_json::to_vec(&msg).unwrap();
        bytes.push(0);
        self.to.write_all(&bytes).unwrap();
        loop {
            let v = self
                .from
                .recv_timeout(std::time::Duration::from_secs(60))
                .unwrap_or_else(|_| panic!("Chromium did not answer {method}"));
            if v["id"] == id {
                assert!(v["error"].is_null(), "{method}: {}", v["error"]);
                return v["result"].clone();
            }
            self.events.push(v);
        }
    }

    /// Waits for an event of a session (one that came already counts).
    fn wait_event(&mut self, session: &str, method: &str) {
        let mine = |v: &serde_json::Value| v["method"] == method && v["sessionId"] == session;
        if let Some(i) = self.events.iter().position(mine) {
            self.events.remove(i);
            return;
        }
        loop {
            let v = self
                .from
                .recv_timeout(std::time::Duration::from_secs(60))
                .unwrap_or_else(|_| panic!("no {method} from Chromium"));
            if mine(&v) {
                return;
            }
            self.events.push(v);
        }
    }

    /// A new tab as a phone: 390 x 844 CSS px at 3 device pixels per px, mobile (the
    /// viewport meta applies), its session's ID.
    fn phone_tab(&mut self) -> String {
        let target = self.call(
            None,
            "Target.createTarget",
            serde_json::json!({"url": "about:blank"}),
        )["targetId"]
            .clone();
        let session = self.call(
            None,
            "Target.attachToTarget",
            serde_json::json!({"targetId": target, "flatten": true}),
        )["sessionId"]
            .as_str()
            .unwrap()
            .to_string();
        let s = Some(session.as_str());
        self.call(
            s,
            "Emulation.setDeviceMetricsOverride",
            serde_json::json!({"width": 390, "height": 844, "deviceScaleFactor": 3, "mobile": true}),
        );
        self.call(s, "Page.enable", serde_json::json!({}));
        session
    }

    /// Loads a page in the tab and evaluates `script` (an expression) once it has loaded and
    /// laid out; its value.
    fn load_and_eval(&mut self, session: &str, url: &str, script: &str) -> serde_json::Value {
        let s = Some(session);
        self.call(s, "Page.navigate", serde_json::json!({"url": url}));
        self.wait_event(session, "Page.loadEventFired");
        let expr = format!(
            "new Promise(r => requestAnimationFrame(() => requestAnimationFrame(() => r(({script})))))"
        );
        let v = self.call(
            s,
            "Runtime.evaluate",
            serde_json::json!({"expression": expr, "awaitPromise": true, "returnByValue": true}),
        );
        assert!(v["exceptionDetails"].is_null(), "{}", v["exceptionDetails"]);
        v["result"]["value"].clone()
    }

    /// One phone screen of the page (390 x 844 CSS px from `y` down), as PNG at the device's
    /// pixels.
    fn screenshot(&mut self, session: &str, y: f64) -> Vec<u8> {
        use base64::Engine;
        let v = self.call(
            Some(session),
            "Page.captureScreenshot",
            serde_json::json!({"format": "png", "captureBeyondViewport": true,
                "clip": {"x": 0, "y": y, "width": 390, "height": 844, "scale": 1}}),
        );
        base64::engine::general_purpose::STANDARD
            .decode(v["data"].as_str().unwrap())
            .unwrap()
    }
}

#[cfg(target_os = "linux")]
impl Drop for Devtools {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// What the phone check measures in a page: the viewport's width, the page's laid-out width,
/// its height, and the smallest text of its inline SVG figures as drawn (px: the font size
/// times the figure's scale; text not laid out, in a closed `<details>`, is not counted).
const PHONE_PROBE: &str = "(() => { let w = [1e9, 'none']; \
    for (const t of document.querySelectorAll('svg text')) { \
      const m = t.getScreenCTM(), r = t.getBoundingClientRect(); \
      if (!m || (r.width == 0 && r.height == 0) || !t.textContent.trim()) continue; \
      const px = parseFloat(getComputedStyle(t).fontSize) * Math.hypot(m.a, m.b); \
      if (px < w[0]) w = [px, t.textContent.trim().slice(0, 40)]; } \
    return {screen: screen.width, inner: window.innerWidth, \
      scroll: document.documentElement.scrollWidth, \
      height: document.documentElement.scrollHeight, text_px: w[0], text: w[1]}; })()";

/// What is wrong with a page on a phone, from `PHONE_PROBE`'s measures: a screen that is not
/// the phone's (the emulation did not hold), a viewport wider than 390 px (a mobile browser
/// zooms out a page that overflows, so its content is shrunk), a page wider than its
/// viewport, and figure text under 9 px.
fn phone_problems(m: &serde_json::Value) -> Vec<String> {
    let mut p = Vec::new();
    if m["screen"] != 390 {
        p.push(format!(
            "the screen is {} px wide, not a 390 px phone",
            m["screen"]
        ));
    }
    if m["inner"] != 390 {
        p.push(format!("the viewport is {} px wide, not 390", m["inner"]));
    }
    if m["scroll"].as_u64().is_none_or(|w| w > 390) {
        p.push(format!("the page is {} px wide", m["scroll"]));
    }
    let px = m["text_px"].as_f64().unwrap_or(0.0);
    if px < 9.0 {
        p.push(format!(
            "`{}` drawn at {px:.2} px",
            m["text"].as_str().unwrap_or("")
        ));
    }
    p
}

#[cfg(target_os = "linux")]
#[test]
fn no_page_scrolls_sideways_at_a_phones_width() {
    let Some(chrome) = chromium() else {
        common::skip(
            "no_page_scrolls_sideways_at_a_phones_width",
            "Chromium is not installed (apt-get install chromium; .ci/run installs it)",
        );
        return;
    };
    let root = tmp("phone");
    let out = root.join("run");
    run_world(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("worlds/two-tunnels.toml"),
        &out,
    );
    let sw = root.join("sweep");
    let o = bin()
        .arg("sweep")
        .arg(fixture("sweep-small.toml"))
        .arg("--out")
        .arg(&sw)
        .output()
        .unwrap();
    assert!(matches!(o.status.code(), Some(0 | 1)));
    let run_of_sweep = std::fs::read_dir(sw.join("runs"))
        .unwrap()
        .flatten()
        .next()
        .unwrap()
        .path()
        .join("report.html");
    let fa = root.join("falsify");
    let o = common::falsify(&fixture("falsify-delay.toml"), &fa, &["--jobs", "2"]);
    assert_eq!(
        o.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    // the screenshots, phone screen by phone screen, stay for a person to look at
    let shots = Path::new(env!("CARGO_TARGET_TMPDIR")).join("phone");
    std::fs::create_dir_all(&shots).unwrap();
    let mut dt = Devtools::start(&chrome, &root.join("profile"));
    let tab = dt.phone_tab();
    // the world's TOML and the versions wrap in their box instead of widening the page; the
    // figures' text stays at least 9 px (they were drawn at 3-4 px)
    for (name, page) in [
        ("run", out.join("report.html")),
        ("sweep", sw.join("report.html")),
        ("run-of-sweep", run_of_sweep),
        ("falsify", fa.join("report.html")),
        ("falsify-minimal", fa.join("runs/minimal/report.html")),
    ] {
        let url = format!("file://{}", page.display());
        let m = dt.load_and_eval(&tab, &url, PHONE_PROBE);
        let height = m["height"].as_f64().unwrap();
        for k in 0..(height / 844.0).ceil().min(12.0) as usize {
            let png = dt.screenshot(&tab, k as f64 * 844.0);
            std::fs::write(shots.join(format!("{name}-{}.png", k + 1)), png).unwrap();
        }
        // a true phone's width (headless Chromium's window alone gives 500 px), no sideways
        // scroll, no text under 9 px
        eprintln!("{name}: {m}");
        let problems = phone_problems(&m);
        assert!(problems.is_empty(), "{}: {problems:?}", page.display());
    }
    drop(dt); // Chromium writes into its profile until it exits
    remove_after_chromium(&root);
}

#[cfg(target_os = "linux")]
#[test]
fn the_phone_check_sees_a_page_too_wide_and_text_too_small() {
    // the measures above are not vacuous: a 600 px table and 5 px figure text are seen, at a
    // true 390 px
    let Some(chrome) = chromium() else {
        common::skip(
            "the_phone_check_sees_a_page_too_wide_and_text_too_small",
            "Chromium is not installed (apt-get install chromium; .ci/run installs it)",
        );
        return;
    };
    let root = tmp("phone-bad");
    std::fs::create_dir_all(&root).unwrap();
    let page = root.join("wide.html");
    std::fs::write(
        &page,
        "<!DOCTYPE html><html><head><meta name=\"viewport\" content=\"width=device-width, initial-scale=1\"></head>\
         <body><div style=\"width:600px\">wide</div><svg viewBox=\"0 0 1000 100\" width=\"100%\">\
         <text x=\"10\" y=\"50\" font-size=\"12\">tiny</text></svg></body></html>",
    )
    .unwrap();
    let mut dt = Devtools::start(&chrome, &root.join("profile"));
    let tab = dt.phone_tab();
    let m = dt.load_and_eval(&tab, &format!("file://{}", page.display()), PHONE_PROBE);
    assert_eq!(m["screen"], 390, "the phone is emulated: {m}");
    let problems = phone_problems(&m);
    assert!(
        problems.iter().any(|p| p.contains("viewport")),
        "{problems:?}"
    );
    assert!(
        problems.iter().any(|p| p.contains("page is")),
        "{problems:?}"
    );
    assert!(
        problems.iter().any(|p| p.contains("`tiny`")),
        "{problems:?}"
    );
    // without the emulation, the window is headless Chromium's smallest
    assert_eq!(
        phone_problems(
            &serde_json::json!({"screen": 800, "inner": 500, "scroll": 500,
            "text_px": 12.0, "text": "x"})
        )
        .len(),
        3
    );
    drop(dt);
    remove_after_chromium(&root);
}

#[test]
fn a_pass_that_flew_over_a_tunnel_says_so() {
    let root = tmp("over");
    let world = Path::new(env!("CARGO_MANIFEST_DIR")).join("worlds/two-tunnels.toml");
    let o = bin()
        .arg("run")
        .arg(&world)
        .args(["--set", "mpc.obstacle_method=constraints", "--out"])
        .arg(root.join("ours"))
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&o.stdout);
    let first = text.lines().next().unwrap();
    assert_eq!(o.status.code(), Some(0), "{text}");
    assert!(first.contains("it went over `second-ceiling`"), "{first}");
    let j: serde_json::Value =
        serde_json::from_slice(&std::fs::read(root.join("ours/report.json")).unwrap()).unwrap();
    assert_eq!(
        j["planner"]["went_over"],
        serde_json::json!(["second-ceiling"])
    );
    // the default world flies through its tunnel: nothing flown over
    let o = bin()
        .args(["run", "-q", "--out"])
        .arg(root.join("fig2"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(0));
    let j: serde_json::Value =
        serde_json::from_slice(&std::fs::read(root.join("fig2/report.json")).unwrap()).unwrap();
    assert_eq!(j["planner"]["went_over"], serde_json::json!([]));
    std::fs::remove_dir_all(&root).unwrap();
}

/// The run's wall-clock start that `flight.mcap` keeps in its metadata (ns since 1970).
fn mcap_start(bytes: &[u8]) -> u64 {
    let summary = mcap::Summary::read(bytes).unwrap().unwrap();
    let index = &summary.metadata_indexes[0];
    let md = mcap::read::metadata(bytes, index).unwrap();
    assert_eq!(md.name, "quadpulley");
    md.metadata["start_unix_ns"].parse().unwrap()
}

/// `foxglove-sdk`'s own `foxglove.SceneUpdate` schema, kept in `tests/schemas/` (see its
/// README for the commit), as a validator.
fn scene_update_schema() -> jsonschema::Validator {
    let path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/schemas/foxglove.SceneUpdate.json");
    let schema: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    assert_eq!(schema["title"], "foxglove.SceneUpdate");
    jsonschema::validator_for(&schema).unwrap()
}

#[test]
fn the_foxglove_schema_check_sees_a_missing_field() {
    // the file of a year ago, before the schema made every field required, would fail it
    let v = scene_update_schema();
    let entity = |texts: bool| {
        let mut e = serde_json::json!({"timestamp": {"sec": 1, "nsec": 0}, "frame_id": "world",
            "id": "x", "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": false, "metadata": [],
            "arrows": [], "cubes": [], "spheres": [], "cylinders": [], "lines": [],
            "triangles": [], "texts": [], "models": []});
        if !texts {
            e.as_object_mut().unwrap().remove("texts");
        }
        serde_json::json!({"deletions": [], "entities": [e]})
    };
    assert!(v.is_valid(&entity(true)));
    assert!(!v.is_valid(&entity(false)));
}

#[test]
fn every_mcap_message_is_valid_against_the_foxglove_sdk_schema_and_collisions_are_labelled() {
    let root = tmp("mcap-fields");
    let out = root.join("run");
    run_world(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("worlds/two-tunnels.toml"),
        &out,
    );
    let bytes = std::fs::read(out.join("flight.mcap")).unwrap();
    let scene_schema = scene_update_schema();
    let mut labelled = Vec::new();
    let mut checked = [0usize; 2];
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
        if m.channel.topic != "/scene" {
            // our own channel against the schema the file declares for it
            let declared: serde_json::Value =
                serde_json::from_slice(&m.channel.schema.as_ref().unwrap().data).unwrap();
            let state = jsonschema::validator_for(&declared).unwrap();
            if let Err(e) = state.validate(&v) {
                panic!("{} at {} ns: {e}", m.channel.topic, m.log_time);
            }
            checked[1] += 1;
            continue;
        }
        let errors: Vec<String> = scene_schema
            .iter_errors(&v)
            .take(5)
            .map(|e| format!("{e} at {}", e.instance_path()))
            .collect();
        assert!(errors.is_empty(), "/scene at {} ns: {errors:?}", m.log_time);
        checked[0] += 1;
        for e in v["entities"].as_array().unwrap() {
            if e["id"] == "collisions" {
                for t in e["texts"].as_array().unwrap() {
                    labelled.push((m.log_time, t["text"].as_str().unwrap().to_string()));
                }
            }
        }
    }
    assert!(checked[0] > 100 && checked[0] == checked[1], "{checked:?}");
    // the cable's cut through the second ceiling (t = 1.57-1.99 s) is labelled while it lasts
    let cut: Vec<_> = labelled
        .iter()
        .filter(|(_, t)| t.starts_with("cable in second-ceiling"))
        .collect();
    assert!(cut.len() >= 8, "{labelled:?}");
    let start: u64 = mcap_start(&bytes);
    assert!(
        cut.iter()
            .all(|(ns, _)| (1.5e9..2.1e9).contains(&((*ns - start) as f64))),
        "{cut:?}"
    );
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn the_falsify_page_gives_robustness_its_unit_and_shows_the_failing_flight() {
    let root = tmp("falsify-page");
    let out = root.join("f");
    let o = common::falsify(&fixture("falsify-delay.toml"), &out, &["--jobs", "2"]);
    assert_eq!(
        o.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(html.contains("(robustness in "), "the unit is said");
    assert!(html.contains("<img class=shot src=\"runs/minimal/side_view.svg\""));
    assert!(out.join("runs/minimal/side_view.svg").is_file());
    // the versions can wrap (in code): a JSON line does not widen the page on a phone
    assert!(html.contains("<p>versions: <code>{"));
    // the found worlds' pages link back to the falsification's
    assert!(out.join("runs/minimal/report.html").is_file());
    for found in ["worst", "minimal"] {
        // (a run that broke has no page)
        let Ok(page) = std::fs::read_to_string(out.join("runs").join(found).join("report.html"))
        else {
            continue;
        };
        assert!(
            page.contains("<a href=\"../../report.html\">&larr; falsify delay</a>"),
            "{found}"
        );
    }
    // the shrink explained: on the page, and each try on the terminal with its own robustness
    // (kept or dropped), not as a "lowest robustness" that goes up and down
    assert!(html.contains("<h2>Shrink</h2>"), "{html}");
    let err = String::from_utf8_lossy(&o.stderr);
    let tries: Vec<&str> = err
        .lines()
        .filter(|l| l.starts_with("[shrink] try "))
        .collect();
    assert!(!tries.is_empty(), "{err}");
    for t in &tries {
        assert!(t.contains(" of at most 12: robustness "), "{t}");
        assert!(
            t.ends_with("still fails: kept") || t.ends_with("does not fail: dropped"),
            "{t}"
        );
        // a failing try is below 0, one that does not fail at or above it
        let kept = t.ends_with("kept");
        let v: f64 = t
            .split("robustness ")
            .nth(1)
            .unwrap()
            .split([' ', ','])
            .next()
            .unwrap()
            .parse()
            .unwrap();
        assert_eq!(kept, v < 0.0, "{t}");
    }
    assert!(!err.contains("[shrink] 1 evaluations"), "{err}");
    let kept_rows = html.matches("yes: still fails").count();
    assert_eq!(
        kept_rows,
        tries.iter().filter(|t| t.ends_with("kept")).count()
    );
    std::fs::remove_dir_all(&root).unwrap();
}

/// Removes a test's folder that a Chromium still exiting may write into (its profile): a few
/// tries, then left for the OS's temp cleaning (a cleanup is not what the test checks).
#[allow(dead_code)]
fn remove_after_chromium(root: &std::path::Path) {
    for _ in 0..20 {
        if std::fs::remove_dir_all(root).is_ok() || !root.exists() {
            return;
        }
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    eprintln!(
        "note: {} left behind (Chromium still writing)",
        root.display()
    );
}
