//! A controller in a child process, over the JSON-lines protocol of [`super::protocol`].
//!
//! Two threads move the bytes (one writes the child's stdin, one reads its stdout into whole
//! lines of at most [`MAX_LINE_BYTES`]), so that every wait is bounded by `controller.timeout_s`
//! even when the child stops reading or writing. Each reply is timed from the moment its step
//! is handed to the writer. The child is reaped on every path: on drop it gets its stdin closed
//! and [`EXIT_GRACE`] to exit, then a kill of its process group (a shell's children too). On
//! Linux it also dies with the thread that started it (`PR_SET_PDEATHSIG`), so an interrupt
//! (Ctrl-C) or a kill of quadpulley takes it along (its own children then only if it passes
//! the signal on: the group is its own, so a terminal's Ctrl-C reaches us, not it).

use super::protocol::{self, MAX_LINE_BYTES, VERSION, quote};
use super::{Controller, Failure, Reply};
use crate::model::{Input, State, idx};
use crate::world::{LateReply, World};
use serde_json::json;
use std::io::{BufRead, BufReader, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{Receiver, RecvTimeoutError, SyncSender, sync_channel};
use std::time::{Duration, Instant};

/// How long a controller has to exit once its stdin is closed, before it is killed.
pub const EXIT_GRACE: Duration = Duration::from_secs(2);
/// The name of the controller's stderr log in a run's outputs.
pub const LOG_FILE: &str = "controller.log";

/// What the reader thread hands over.
enum Line {
    Text(Vec<u8>),
    TooLong(Vec<u8>),
    Eof,
    Failed(String),
}

/// A running external controller.
pub struct External {
    child: Child,
    to_child: Option<SyncSender<Vec<u8>>>,
    from_child: Receiver<Line>,
    timeout: Duration,
    late: LateReply,
    /// The command as given.
    pub command: Vec<String>,
    /// The name it gave in its hello.
    pub name: Option<String>,
    /// The version it gave in its hello.
    pub version: Option<String>,
    /// Where its stderr goes (`None`: to ours).
    pub log: Option<PathBuf>,
    /// Where the log is once the run's outputs are in place (messages name this one: `log`
    /// may be in a staging folder that is renamed at the end).
    pub log_shown: Option<PathBuf>,
    plan: Vec<State>,
    finished: bool,
    /// When the last message was handed over: a reply's time runs from there (a wait
    /// started later would miss the time this thread was not scheduled).
    sent_at: Instant,
    overheads_ms: Vec<f64>,
}

impl External {
    /// Starts the world's `[controller]` and exchanges hellos; its stderr goes to
    /// `log_dir/controller.log` (to ours without a folder). An error is a sentence for the user.
    pub fn start(world: &World, log_dir: Option<&Path>) -> Result<Self, String> {
        let spec = world
            .spec
            .controller
            .as_ref()
            .ok_or("the world has no [controller]")?;
        let command = spec.command.clone();
        let shown = show(&command);
        // relative paths are the world file's, or ours for a command given on the command line
        let dir = spec.cwd.clone().unwrap_or_else(|| {
            Path::new(&world.source)
                .parent()
                .filter(|p| Path::new(&world.source).is_file() && !p.as_os_str().is_empty())
                .map_or_else(|| PathBuf::from("."), Path::to_path_buf)
        });
        if !dir.is_dir() {
            return Err(format!(
                "controller {shown}: the folder to run it in, {}, is not a folder",
                dir.display()
            ));
        }
        let program = if command[0].contains('/') {
            dir.join(&command[0])
        } else {
            PathBuf::from(&command[0])
        };
        let log = log_dir.map(|d| d.join(LOG_FILE));
        let stderr =
            match &log {
                Some(p) => Stdio::from(std::fs::File::create(p).map_err(|e| {
                    format!("{}: cannot write the controller's log: {e}", p.display())
                })?),
                None => Stdio::inherit(),
            };
        let mut cmd = Command::new(&program);
        cmd.args(&command[1..])
            .current_dir(&dir)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(stderr);
        die_with_parent(&mut cmd);
        let mut child = cmd.spawn().map_err(|e| match e.kind() {
            std::io::ErrorKind::NotFound => format!(
                "controller {shown}: `{}` not found (run in {})",
                command[0],
                dir.display()
            ),
            std::io::ErrorKind::PermissionDenied => {
                format!("controller {shown}: `{}` is not executable", command[0])
            }
            _ => format!("controller {shown}: cannot start it: {e}"),
        })?;
        let stdin = child.stdin.take().expect("piped");
        let stdout = child.stdout.take().expect("piped");
        let (to_child, rx) = sync_channel::<Vec<u8>>(4);
        std::thread::spawn(move || write_lines(stdin, rx));
        let (tx, from_child) = sync_channel::<Line>(4);
        std::thread::spawn(move || read_lines(stdout, tx));
        let mut ext = External {
            child,
            to_child: Some(to_child),
            from_child,
            timeout: Duration::from_secs_f64(spec.timeout_s),
            late: spec.late,
            command,
            name: None,
            version: None,
            log_shown: log.clone(),
            log,
            plan: Vec::new(),
            finished: false,
            sent_at: Instant::now(),
            overheads_ms: Vec::new(),
        };
        let hello = json!({
            "type": "hello",
            "protocol": VERSION,
            "tool": "quadpulley",
            "tool_version": env!("CARGO_PKG_VERSION"),
            // for `quadpulley model --world FILE` (the model's right-hand side, RK4 steps)
            "tool_path": std::env::current_exe().ok(),
            "world_file": Path::new(&world.source).is_file().then(|| std::path::absolute(&world.source).ok()).flatten(),
            "seed": world.spec.simulation.seed,
            "dt": world.spec.mpc.dt,
            "t_final": world.spec.simulation.t_final,
            "plant_step": world.spec.simulation.step,
            "state_names": idx::NAMES,
            "input_names": idx::INPUT_NAMES,
            "units": "SI: m, rad, m/s, rad/s, N, N m; angles roll-pitch-yaw (ZYX), inputs thrust, body moments, winch torque",
            "world": world.spec,
            "plates": world.plates,
        });
        ext.send(&hello);
        // the log is in a staging folder that a failed start removes: its end goes in the message
        let line = ext.receive().map_err(|(what, _)| {
            let what = what.split("; its stderr is in").next().unwrap_or_default();
            format!("controller {shown}: no hello: {what}{}", ext.log_tail())
        })?;
        let (name, version) = protocol::hello_reply(&line.0).map_err(|e| {
            format!(
                "controller {shown}: its hello {}: {e}{}",
                quote(&line.0),
                ext.log_tail()
            )
        })?;
        ext.name = name;
        ext.version = version;
        Ok(ext)
    }

    /// The command, its name and version, for reports.
    pub fn label(&self) -> String {
        let mut s = format!("external controller {}", show(&self.command));
        match (&self.name, &self.version) {
            (Some(n), Some(v)) => s += &format!(" ({n} {v})"),
            (Some(n), None) => s += &format!(" ({n})"),
            (None, Some(v)) => s += &format!(" (version {v})"),
            (None, None) => {}
        }
        s
    }

    fn send(&mut self, msg: &serde_json::Value) {
        let mut line = serde_json::to_vec(msg).expect("numbers and strings");
        line.push(b'\n');
        self.sent_at = Instant::now();
        // a closed pipe shows as the reader's end of file
        if let Some(tx) = &self.to_child {
            let _ = tx.send(line);
        }
    }

    /// The next non-blank line and its time since the last message sent; an error names what
    /// happened, and whether the child is gone.
    fn receive(&mut self) -> Result<(Vec<u8>, Duration), (String, bool)> {
        let start = self.sent_at;
        loop {
            let left = self.timeout.saturating_sub(start.elapsed());
            match self.from_child.recv_timeout(left) {
                Ok(Line::Text(t)) if t.iter().all(u8::is_ascii_whitespace) => continue,
                Ok(Line::Text(t)) => return Ok((t, start.elapsed())),
                Ok(Line::TooLong(t)) => {
                    self.kill();
                    return Err((
                        format!(
                            "wrote a line longer than {} MiB: {}",
                            MAX_LINE_BYTES >> 20,
                            quote(&t)
                        ),
                        true,
                    ));
                }
                Ok(Line::Failed(e)) => {
                    self.kill();
                    return Err((format!("cannot read its output: {e}"), true));
                }
                Ok(Line::Eof) | Err(RecvTimeoutError::Disconnected) => {
                    let status = self.reap(EXIT_GRACE);
                    return Err((
                        format!("exited ({status}) without a reply{}", self.see_log()),
                        true,
                    ));
                }
                Err(RecvTimeoutError::Timeout) => {
                    self.kill();
                    return Err((
                        format!(
                            "no reply within {} s (controller.timeout_s): killed{}",
                            self.timeout.as_secs_f64(),
                            self.see_log()
                        ),
                        true,
                    ));
                }
            }
        }
    }

    /// The last lines of the stderr log, for a message.
    fn log_tail(&self) -> String {
        let Some(text) = self.log.as_ref().and_then(|p| std::fs::read(p).ok()) else {
            return String::new();
        };
        let text = String::from_utf8_lossy(&text);
        let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
        if lines.is_empty() {
            return String::new();
        }
        let tail = lines[lines.len().saturating_sub(3)..].join(" | ");
        format!("; its stderr ended: {}", quote(tail.as_bytes()))
    }

    fn see_log(&self) -> String {
        self.log_shown.as_ref().map_or(String::new(), |p| {
            format!("; its stderr is in {}", p.display())
        })
    }

    /// Waits up to `grace` for the child to exit, then kills it; its exit status in words.
    fn reap(&mut self, grace: Duration) -> String {
        self.to_child = None;
        let start = Instant::now();
        loop {
            match self.child.try_wait() {
                Ok(Some(s)) => return status_words(s),
                Ok(None) if start.elapsed() < grace => std::thread::sleep(Duration::from_millis(5)),
                _ => {
                    self.kill();
                    return "still running: killed".into();
                }
            }
        }
    }

    fn kill(&mut self) {
        self.to_child = None;
        #[cfg(target_os = "linux")]
        if self.child.try_wait().is_ok_and(|s| s.is_none()) {
            // SAFETY: a plain syscall; the group is the child's own (set before its exec)
            unsafe {
                libc::kill(-(self.child.id() as libc::pid_t), libc::SIGKILL);
            }
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Drop for External {
    fn drop(&mut self) {
        self.reap(EXIT_GRACE);
    }
}

impl Controller for External {
    fn name(&self) -> Option<String> {
        Some(self.label())
    }
    fn qp_backend(&self) -> String {
        "external".into()
    }
    fn step(&mut self, k: usize, t: f64, x: &State, u_applied: &Input) -> Result<Reply, Failure> {
        let fail = |message: String| Failure {
            step: k,
            t_s: t,
            message,
        };
        self.send(&json!({ "type": "step", "k": k, "t": t, "x": x, "u_applied": u_applied }));
        let (line, waited) = self.receive().map_err(|(m, _)| fail(m))?;
        let r = protocol::step_reply(&line).map_err(|e| {
            self.kill();
            fail(format!("wrote {}: {e}", quote(&line)))
        })?;
        self.plan = r.plan;
        let waited_ms = waited.as_secs_f64() * 1e3;
        if let Some(s) = r.solve_ms {
            self.overheads_ms.push(waited_ms - s);
        }
        Ok(Reply {
            u: r.u,
            info: r.solver.info(waited_ms),
            force_estimate: r.estimate,
            estimator_s: 0.0,
            fallback: r.solver.fallback,
        })
    }
    fn plan(&self) -> &[State] {
        &self.plan
    }
    fn holds_late_replies(&self) -> bool {
        self.late == LateReply::Hold
    }
    fn reply_overheads_ms(&self) -> &[f64] {
        &self.overheads_ms
    }
    fn finish(&mut self, summary: &serde_json::Value) {
        if !self.finished {
            self.finished = true;
            let mut bye = summary.clone();
            bye["type"] = json!("bye");
            self.send(&bye);
        }
    }
}

/// A command as a person would type it.
pub fn show(command: &[String]) -> String {
    format!(
        "`{}`",
        shlex::try_join(command.iter().map(String::as_str)).unwrap_or_else(|_| command.join(" "))
    )
}

fn status_words(s: std::process::ExitStatus) -> String {
    #[cfg(unix)]
    {
        use std::os::unix::process::ExitStatusExt;
        if let Some(sig) = s.signal() {
            return format!("killed by signal {sig}");
        }
    }
    match s.code() {
        Some(c) => format!("exit status {c}"),
        None => "no exit status".into(),
    }
}

fn write_lines(mut stdin: std::process::ChildStdin, rx: Receiver<Vec<u8>>) {
    for line in rx {
        if stdin.write_all(&line).and_then(|_| stdin.flush()).is_err() {
            return;
        }
    }
}

fn read_lines(stdout: impl Read, tx: SyncSender<Line>) {
    let mut r = BufReader::with_capacity(1 << 16, stdout);
    let mut buf = Vec::new();
    loop {
        let avail = match r.fill_buf() {
            Ok(b) => b,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(e) => {
                let _ = tx.send(Line::Failed(e.to_string()));
                return;
            }
        };
        if avail.is_empty() {
            if !buf.is_empty() {
                let _ = tx.send(Line::Text(std::mem::take(&mut buf)));
            }
            let _ = tx.send(Line::Eof);
            return;
        }
        let (take, end) = match avail.iter().position(|&b| b == b'\n') {
            Some(i) => (i, true),
            None => (avail.len(), false),
        };
        buf.extend_from_slice(&avail[..take]);
        r.consume(take + usize::from(end));
        if buf.len() > MAX_LINE_BYTES {
            buf.truncate(4 * protocol::QUOTE_CHARS);
            let _ = tx.send(Line::TooLong(buf));
            return;
        }
        if end && tx.send(Line::Text(std::mem::take(&mut buf))).is_err() {
            return;
        }
    }
}

/// On Linux the child gets SIGKILL when the thread that started it dies (our exit, a kill, an
/// interrupt), so no controller outlives the run.
#[cfg(target_os = "linux")]
fn die_with_parent(cmd: &mut Command) {
    use std::os::unix::process::CommandExt;
    // SAFETY: prctl is async-signal-safe, and the closure touches no memory of the parent.
    unsafe {
        cmd.pre_exec(|| {
            if libc::setpgid(0, 0) != 0 || libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
}

#[cfg(not(target_os = "linux"))]
fn die_with_parent(_cmd: &mut Command) {}
