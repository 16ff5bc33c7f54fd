//! The README and the user guide in `docs/`: every command in a block marked runnable runs with
//! the built binary and exits as the block says, no command block goes unmarked, and every
//! relative link resolves. The conventions are those of `docs/writing.md`.

mod common;

use pulldown_cmark::{CodeBlockKind, Event, Parser, Tag, TagEnd};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Every page checked here: the README and each chapter of `docs/` (one test each below).
const PAGES: &[&str] = &[
    "README.md",
    "docs/SUMMARY.md",
    "docs/introduction.md",
    "docs/commands.md",
    "docs/worlds.md",
    "docs/planners.md",
    "docs/audit.md",
    "docs/plant.md",
    "docs/reports.md",
    "docs/sweeps.md",
    "docs/ci.md",
    "docs/outputs.md",
    "docs/falsification.md",
    "docs/controller.md",
    "docs/benchmark.md",
    "docs/paper.md",
    "docs/layout.md",
    "docs/writing.md",
];

/// How many blocks may be shown without being run, across all pages (each with its reason).
const MAX_NOT_RUN: usize = 8;

/// A command ends after this long: a hung command fails its block instead of the suite.
const COMMAND_TIMEOUT: Duration = Duration::from_secs(600);

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

/// What a fenced block is, from its info string.
#[derive(Debug, PartialEq)]
enum Kind {
    /// Commands to run; the last must exit with `exit`, the others with 0.
    Run { exit: i32, needs: Option<String> },
    /// Shown, not run, for the reason given.
    NotRun(String),
    /// A file to write into the page's folder before the blocks that follow it.
    File(String),
    /// Anything else (TOML, Python, ...), shown as it is.
    Other,
}

#[derive(Debug)]
struct Block {
    line: usize,
    info: String,
    text: String,
}

/// The languages of command blocks: each must say `runnable` or `not-runnable`.
const SHELLS: &[&str] = &["", "sh", "bash", "shell", "console"];

fn kind(info: &str) -> Result<Kind, String> {
    let info = info.trim();
    let (lang, rest) = info.split_once(char::is_whitespace).unwrap_or((info, ""));
    let rest = rest.trim();
    if lang == "toml"
        && let Some(path) = rest.strip_prefix("file=")
    {
        return Ok(Kind::File(path.trim().to_string()));
    }
    if !SHELLS.contains(&lang) {
        return Ok(Kind::Other);
    }
    if let Some(reason) = rest.strip_prefix("not-runnable") {
        let reason = reason.trim_start_matches(':').trim();
        if reason.is_empty() {
            return Err(format!(
                "`{info}`: a block not run says why (`not-runnable: REASON`)"
            ));
        }
        return Ok(Kind::NotRun(reason.to_string()));
    }
    let mut words = rest.split_whitespace();
    if words.next() != Some("runnable") {
        return Err(format!(
            "`{info}`: a block of commands says `runnable` or `not-runnable: REASON`"
        ));
    }
    let (mut exit, mut needs) = (0, None);
    for w in words {
        if let Some(n) = w.strip_prefix("exit=") {
            exit = n
                .parse()
                .map_err(|_| format!("`{info}`: exit={n} is not an exit code"))?;
        } else if let Some(n) = w.strip_prefix("needs=") {
            if n != "python3-numpy" {
                return Err(format!("`{info}`: unknown need {n} (known: python3-numpy)"));
            }
            needs = Some(n.to_string());
        } else {
            return Err(format!("`{info}`: unknown word `{w}`"));
        }
    }
    Ok(Kind::Run { exit, needs })
}

/// The fenced blocks of a page, with the line each starts on.
fn blocks(md: &str) -> Vec<Block> {
    let line_of = |offset: usize| md[..offset].matches('\n').count() + 1;
    let mut out = Vec::new();
    let mut current: Option<Block> = None;
    for (ev, range) in Parser::new(md).into_offset_iter() {
        match ev {
            Event::Start(Tag::CodeBlock(k)) => {
                let info = match k {
                    CodeBlockKind::Fenced(i) => i.to_string(),
                    // an indented block is a command block without a language
                    CodeBlockKind::Indented => String::new(),
                };
                current = Some(Block {
                    line: line_of(range.start),
                    info,
                    text: String::new(),
                });
            }
            Event::Text(t) => {
                if let Some(b) = current.as_mut() {
                    b.text.push_str(&t);
                }
            }
            Event::End(TagEnd::CodeBlock) => out.extend(current.take()),
            _ => {}
        }
    }
    out
}

/// The commands of a block: one a line, `\` at a line's end joining the next, blank lines and
/// comment lines left out.
fn commands(text: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut acc = String::new();
    for line in text.lines() {
        if let Some(head) = line.strip_suffix('\\') {
            acc.push_str(head);
            acc.push(' ');
            continue;
        }
        acc.push_str(line);
        let cmd = std::mem::take(&mut acc);
        let t = cmd.trim();
        if !t.is_empty() && !t.starts_with('#') {
            out.push(t.to_string());
        }
    }
    out
}

/// GitHub's anchor of a heading: lower case, spaces to `-`, other punctuation dropped.
fn slug(heading: &str) -> String {
    heading
        .trim()
        .to_lowercase()
        .chars()
        .filter_map(|c| match c {
            ' ' => Some('-'),
            c if c.is_alphanumeric() || c == '-' || c == '_' => Some(c),
            _ => None,
        })
        .collect()
}

/// The anchors of a page's headings.
fn anchors(md: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut heading: Option<String> = None;
    for ev in Parser::new(md) {
        match ev {
            Event::Start(Tag::Heading { .. }) => heading = Some(String::new()),
            Event::Text(t) | Event::Code(t) => {
                if let Some(h) = heading.as_mut() {
                    h.push_str(&t);
                }
            }
            Event::End(TagEnd::Heading(_)) => out.extend(heading.take().map(|h| slug(&h))),
            _ => {}
        }
    }
    out
}

/// The relative links and images of the page at `page` that do not resolve: a file (or
/// folder) that does not exist, or a `#anchor` that is no heading of the Markdown page named.
fn dead_links(md: &str, page: &Path) -> Vec<String> {
    let dir = page.parent().unwrap();
    let mut dead = Vec::new();
    for ev in Parser::new(md) {
        let dest = match ev {
            Event::Start(Tag::Link { dest_url, .. })
            | Event::Start(Tag::Image { dest_url, .. }) => dest_url.to_string(),
            _ => continue,
        };
        if dest.contains("://") || dest.starts_with("mailto:") {
            continue;
        }
        let (file, anchor) = dest.split_once('#').unwrap_or((&dest, ""));
        let target = if file.is_empty() {
            page.to_path_buf()
        } else {
            dir.join(file)
        };
        if !target.exists() {
            dead.push(format!("{dest} (no file {})", target.display()));
            continue;
        }
        if !anchor.is_empty() && target.extension().is_some_and(|e| e == "md") {
            let text = std::fs::read_to_string(&target).unwrap();
            if !anchors(&text).iter().any(|a| a == anchor) {
                dead.push(format!(
                    "{dest} (no heading #{anchor} in {})",
                    target.display()
                ));
            }
        }
    }
    dead
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap().flatten() {
        let p = e.path();
        let dest = to.join(e.file_name());
        if p.is_dir() {
            copy_dir(&p, &dest);
        } else {
            std::fs::copy(&p, &dest).unwrap();
        }
    }
}

/// `cargo run --release -- ARGS` runs the built binary; any other cargo command fails.
const CARGO_SHIM: &str = r#"cargo() { if [ "$1" = run ] && [ "$2" = --release ] && [ "$3" = -- ]; then shift 3; quadpulley "$@"; else echo "tests/docs.rs: only 'cargo run --release -- ARGS' runs in a runnable block" >&2; return 97; fi; }"#;

/// Runs one command of a page in its folder; its exit code (or -1 when killed) and output.
fn run_command(dir: &Path, cmd: &str) -> (i32, String, Duration) {
    let bin_dir = Path::new(env!("CARGO_BIN_EXE_quadpulley"))
        .parent()
        .unwrap();
    let path = std::env::join_paths(std::iter::once(bin_dir.to_path_buf()).chain(
        std::env::split_paths(&std::env::var_os("PATH").unwrap_or_default()),
    ))
    .unwrap();
    let home = dir.join("home");
    std::fs::create_dir_all(&home).unwrap();
    let log = dir.join(".command.log");
    let t0 = Instant::now();
    let mut child = Command::new("sh")
        .arg("-c")
        .arg(format!("{CARGO_SHIM}\n{cmd}"))
        .current_dir(dir)
        .env("PATH", path)
        .env("HOME", &home)
        .env("NO_COLOR", "1")
        .env_remove("CLICOLOR_FORCE")
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(&log).unwrap())
        .stderr(std::fs::File::options().append(true).open(&log).unwrap())
        .spawn()
        .unwrap();
    let code = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s.code().unwrap_or(-1);
        }
        if t0.elapsed() > COMMAND_TIMEOUT {
            let _ = child.kill();
            let _ = child.wait();
            break -1;
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let out = String::from_utf8_lossy(&std::fs::read(&log).unwrap()).into_owned();
    std::fs::remove_file(&log).unwrap();
    (code, out, t0.elapsed())
}

fn numpy() -> bool {
    Command::new("python3")
        .args(["-c", "import numpy"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

/// Checks one page: its blocks are marked, its links resolve, and its runnable blocks run in
/// a folder of its own as they say. The failures, each with its place.
fn check_page(rel: &str, dir: &Path) -> Vec<String> {
    let page = root().join(rel);
    let md = std::fs::read_to_string(&page).unwrap();
    let mut failures: Vec<String> = dead_links(&md, &page)
        .into_iter()
        .map(|d| format!("{rel}: dead link {d}"))
        .collect();
    let _ = std::fs::remove_dir_all(dir);
    copy_dir(&root().join("worlds"), &dir.join("worlds"));
    copy_dir(&root().join("examples"), &dir.join("examples"));
    for b in blocks(&md) {
        let at = format!("{rel}:{}", b.line);
        match kind(&b.info) {
            Err(e) => failures.push(format!("{at}: {e}")),
            Ok(Kind::Other | Kind::NotRun(_)) => {}
            Ok(Kind::File(path)) => {
                let dest = dir.join(&path);
                std::fs::create_dir_all(dest.parent().unwrap()).unwrap();
                std::fs::write(dest, &b.text).unwrap();
            }
            Ok(Kind::Run { exit, needs }) => {
                if needs.is_some() && !numpy() {
                    common::skip(
                        &format!("the block at {at}"),
                        "python3 with NumPy is not installed",
                    );
                    continue;
                }
                let cmds = commands(&b.text);
                if cmds.is_empty() {
                    failures.push(format!("{at}: a runnable block without a command"));
                }
                for (i, cmd) in cmds.iter().enumerate() {
                    let want = if i + 1 == cmds.len() { exit } else { 0 };
                    let (code, out, took) = run_command(dir, cmd);
                    eprintln!("{at}: `{cmd}`: exit {code} in {:.1} s", took.as_secs_f64());
                    if code != want {
                        let tail: String = out
                            .lines()
                            .rev()
                            .take(15)
                            .collect::<Vec<_>>()
                            .into_iter()
                            .rev()
                            .collect::<Vec<_>>()
                            .join("\n");
                        failures.push(format!(
                            "{at}: `{cmd}` exited {code}, the block says {want}:\n{tail}"
                        ));
                    }
                }
            }
        }
    }
    failures
}

fn check(rel: &str) {
    let name = rel.replace(['/', '.'], "-");
    let dir = common::tmp(&format!("docs-{name}"));
    let failures = check_page(rel, &dir);
    assert!(failures.is_empty(), "\n{}", failures.join("\n\n"));
    std::fs::remove_dir_all(&dir).unwrap();
}

macro_rules! pages {
    ($($name:ident => $rel:literal),* $(,)?) => {
        $(#[test] fn $name() { check($rel); })*
        /// The pages that have a test above, to check that none is left out.
        const TESTED: &[&str] = &[$($rel),*];
    };
}

pages! {
    readme => "README.md",
    summary => "docs/SUMMARY.md",
    introduction => "docs/introduction.md",
    commands_page => "docs/commands.md",
    worlds_page => "docs/worlds.md",
    planners_page => "docs/planners.md",
    audit_page => "docs/audit.md",
    plant_page => "docs/plant.md",
    reports_page => "docs/reports.md",
    sweeps_page => "docs/sweeps.md",
    ci_page => "docs/ci.md",
    outputs_page => "docs/outputs.md",
    falsification_page => "docs/falsification.md",
    controller_page => "docs/controller.md",
    benchmark_page => "docs/benchmark.md",
    paper_page => "docs/paper.md",
    layout_page => "docs/layout.md",
    writing_page => "docs/writing.md",
}

#[test]
fn every_page_is_checked_and_listed_in_the_summary() {
    let mut on_disk = vec!["README.md".to_string()];
    for e in std::fs::read_dir(root().join("docs")).unwrap().flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        if name.ends_with(".md") {
            on_disk.push(format!("docs/{name}"));
        }
    }
    on_disk.sort();
    let mut listed: Vec<String> = PAGES.iter().map(|s| s.to_string()).collect();
    listed.sort();
    assert_eq!(on_disk, listed, "PAGES lists every Markdown page");
    let mut tested: Vec<String> = TESTED.iter().map(|s| s.to_string()).collect();
    tested.sort();
    assert_eq!(tested, listed, "each page has its test");
    // mdBook builds only the chapters its summary names
    let summary = std::fs::read_to_string(root().join("docs/SUMMARY.md")).unwrap();
    for p in PAGES.iter().filter_map(|p| p.strip_prefix("docs/")) {
        if p != "SUMMARY.md" {
            assert!(
                summary.contains(&format!("({p})")),
                "SUMMARY.md leaves out {p}"
            );
        }
    }
}

#[test]
fn few_blocks_are_shown_without_being_run() {
    let mut not_run = Vec::new();
    let mut run = 0;
    for rel in PAGES {
        let md = std::fs::read_to_string(root().join(rel)).unwrap();
        for b in blocks(&md) {
            match kind(&b.info) {
                Ok(Kind::NotRun(why)) => not_run.push(format!("{rel}:{}: {why}", b.line)),
                Ok(Kind::Run { .. }) => run += 1,
                _ => {}
            }
        }
    }
    assert!(
        not_run.len() <= MAX_NOT_RUN,
        "{} blocks not run (at most {MAX_NOT_RUN}):\n{}",
        not_run.len(),
        not_run.join("\n")
    );
    assert!(run >= 20, "only {run} runnable blocks");
}

#[test]
fn the_moved_sections_keep_their_anchors() {
    // the chapters that other pages and the source's comments point to by heading
    for (page, heading) in [
        ("docs/reports.md", "outputs-of-run"),
        ("docs/planners.md", "a-planner-on-the-true-geometry"),
        ("docs/sweeps.md", "shards"),
        ("docs/falsification.md", "margins"),
    ] {
        let md = std::fs::read_to_string(root().join(page)).unwrap();
        assert!(
            anchors(&md).iter().any(|a| a == heading),
            "{page}#{heading}"
        );
    }
}

// The checker itself: each rule catches what breaks it.

#[test]
fn an_unmarked_or_unexplained_command_block_is_refused() {
    assert!(kind("sh").is_err());
    assert!(kind("").is_err());
    assert!(kind("bash runnable exit=one").is_err());
    assert!(kind("sh not-runnable").is_err());
    assert!(kind("sh runnable sometimes").is_err());
    assert_eq!(
        kind("sh runnable exit=2").unwrap(),
        Kind::Run {
            exit: 2,
            needs: None
        }
    );
    assert_eq!(
        kind("sh not-runnable: minutes").unwrap(),
        Kind::NotRun("minutes".into())
    );
    assert_eq!(
        kind("toml file=worlds/a.toml").unwrap(),
        Kind::File("worlds/a.toml".into())
    );
    assert_eq!(kind("toml").unwrap(), Kind::Other);
    assert_eq!(kind("python").unwrap(), Kind::Other);
    let md = "text\n\n```\nquadpulley run\n```\n\n    quadpulley run\n";
    let b = blocks(md);
    assert_eq!(b.len(), 2);
    assert_eq!(b[0].line, 3);
    assert!(b.iter().all(|b| kind(&b.info).is_err()));
}

#[test]
fn commands_join_continued_lines_and_skip_comments() {
    assert_eq!(
        commands("# a comment\nquadpulley run \\\n  --plant model   # inline\n\nquadpulley man\n"),
        vec![
            "quadpulley run    --plant model   # inline".to_string(),
            "quadpulley man".to_string()
        ]
    );
}

#[test]
fn a_wrong_exit_code_and_a_dead_link_fail_the_page() {
    let dir = common::tmp("docs-checker");
    std::fs::create_dir_all(&dir).unwrap();
    let page = root()
        .join("target")
        .join(format!("docs-checker-{}.md", std::process::id()));
    let md = "[gone](no-such-file.md) [here](../README.md#nowhere) [ok](#a-page)\n\n# A page\n\n\
        ```sh runnable\nquadpulley check worlds/no-such-world.toml\n```\n\n\
        ```sh runnable exit=2\nquadpulley check worlds/no-such-world.toml\n```\n\n\
        ```sh runnable\ncargo build --release\n```\n\n\
        ```toml file=worlds/w.toml\nname = \"w\"\n```\n\n\
        ```sh runnable\nquadpulley check worlds/w.toml\ncargo run --release -- check worlds/w.toml\n```\n";
    std::fs::write(&page, md).unwrap();
    let rel = page
        .strip_prefix(root())
        .unwrap()
        .to_str()
        .unwrap()
        .to_string();
    let failures = check_page(&rel, &dir);
    std::fs::remove_file(&page).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(failures.len(), 4, "{failures:#?}");
    assert!(failures[0].contains("no-such-file.md"), "{failures:#?}");
    assert!(failures[1].contains("#nowhere"), "{failures:#?}");
    assert!(
        failures[2].contains(":5: `quadpulley check"),
        "{failures:#?}"
    );
    assert!(
        failures[2].contains("exited 2, the block says 0"),
        "{failures:#?}"
    );
    assert!(
        failures[3].contains("`cargo build --release` exited 97"),
        "{failures:#?}"
    );
}

#[test]
fn slugs_are_githubs() {
    assert_eq!(slug("Outputs of `run`"), "outputs-of-run");
    assert_eq!(slug("The paper's planner"), "the-papers-planner");
    assert_eq!(
        slug("Output folders: nothing of yours is lost"),
        "output-folders-nothing-of-yours-is-lost"
    );
}

#[test]
fn every_shipped_world_sweep_and_spec_is_in_the_worlds_library() {
    let page = std::fs::read_to_string(root().join("docs/worlds.md")).unwrap();
    let mut missing = Vec::new();
    for (dir, prefix) in [
        ("worlds", ""),
        ("worlds/sweeps", "sweeps/"),
        ("worlds/falsify", "falsify/"),
    ] {
        for e in std::fs::read_dir(root().join(dir)).unwrap() {
            let p = e.unwrap().path();
            if p.extension().is_some_and(|x| x == "toml") {
                let name = format!("`{prefix}{}`", p.file_stem().unwrap().to_string_lossy());
                // a row of its own, or a range like `paper-fig4a` .. `paper-fig4d`
                let listed = page
                    .lines()
                    .any(|l| l.starts_with('|') && l.contains(&name));
                let in_range = name.starts_with("`paper-fig")
                    && page.contains("`paper-fig4a` .. `paper-fig4d`")
                    && page.contains("`paper-fig5a` .. `paper-fig5c`");
                if !listed && !in_range {
                    missing.push(name);
                }
            }
        }
    }
    assert!(
        missing.is_empty(),
        "not in docs/worlds.md's library: {missing:?}"
    );
}
