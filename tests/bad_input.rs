//! The bad-input corpus (`tests/bad-input/`) through the real binary: every file fails with exit
//! code 1 and a message naming the file, the place and the problem, quickly and in little memory.
//!
//! Each `pinhole info FILE` must finish within [`TIME_LIMIT`] and peak below [`RSS_LIMIT_KB`] of
//! resident memory, measured per child with `wait4` (the kernel's `ru_maxrss`). The corpus files
//! are a few kilobytes at most, so 100 MB is generous for the binary itself (about 10 MB) and
//! still far below what honouring a declared count such as `element vertex 4000000000` would
//! take.
//!
//! The manifest, `tests/bad-input/MANIFEST.tsv`, must list every file in the folder, and
//! `tests/bad-input/warn-only/MANIFEST.tsv` lists files that load with a warning.

#![cfg(unix)]

mod common;

use common::{root, xdg_runtime_dir};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Wall-clock limit for one run.
const TIME_LIMIT: Duration = Duration::from_secs(1);
/// Peak resident memory limit for one run, in kilobytes (100 MB).
const RSS_LIMIT_KB: i64 = 100 * 1000;
/// Files in the corpus folder that are not corpus entries.
const NOT_ENTRIES: [&str; 3] = ["MANIFEST.tsv", "README.md", "make_corpus.py"];

struct Entry {
    file: String,
    location: String,
    problem: String,
}

fn manifest(dir: &Path) -> Vec<Entry> {
    let text = std::fs::read_to_string(dir.join("MANIFEST.tsv")).unwrap();
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.starts_with('#') && !l.trim().is_empty())
        .map(|(i, l)| {
            let cols: Vec<&str> = l.split('\t').collect();
            assert_eq!(
                cols.len(),
                3,
                "MANIFEST.tsv:{}: expected file, location, problem",
                i + 1
            );
            Entry {
                file: cols[0].into(),
                location: cols[1].into(),
                problem: cols[2].into(),
            }
        })
        .collect()
}

struct Run {
    code: Option<i32>,
    stderr: String,
    elapsed: Duration,
    max_rss_kb: i64,
}

/// Set in the environment of the copy of this test binary that launches one `pinhole` run.
const LAUNCH_ENV: &str = "PINHOLE_BAD_INPUT_LAUNCH";

/// Run `pinhole info FILE` and measure it alone.
///
/// The kernel records in a process's `ru_maxrss` the resident high-water mark of the address
/// space it `exec`s from, and `Command` spawns with vfork semantics, so a child of this test
/// process would report this process's memory (easily 200 MB once a failing test has
/// symbolised a backtrace). A fresh copy of this binary, in [`launcher`], is the parent instead:
/// it is a few megabytes, waits with `wait4` for the child's own rusage, and prints it.
fn run(file: &Path) -> Run {
    let out = Command::new(std::env::current_exe().unwrap())
        .args(["launcher", "--exact", "--nocapture", "--test-threads=1"])
        .env(LAUNCH_ENV, file)
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    let Some(line) = stdout
        .lines()
        .find_map(|l| l.split_once("LAUNCHED ").map(|(_, r)| r))
    else {
        panic!(
            "the launcher printed no result for {}:\n{stdout}\n{}",
            file.display(),
            String::from_utf8_lossy(&out.stderr)
        );
    };
    let v: Vec<i64> = line
        .split_ascii_whitespace()
        .map(|w| w.parse().unwrap())
        .collect();
    Run {
        code: (v[0] >= 0).then_some(v[0] as i32),
        stderr: String::from_utf8_lossy(&out.stderr).into_owned(),
        elapsed: Duration::from_micros(v[1] as u64),
        max_rss_kb: v[2],
    }
}

/// Not a test of its own: in the copy of this binary that [`run`] starts, spawn `pinhole`, wait
/// for it and print `LAUNCHED <exit code> <microseconds> <peak RSS kB>`. Its stderr passes
/// straight through.
#[test]
// The child is reaped by `wait4` (which std's `wait` cannot replace: it returns no rusage).
#[allow(clippy::zombie_processes)]
fn launcher() {
    let Some(file) = std::env::var_os(LAUNCH_ENV) else {
        return;
    };
    let xdg = xdg_runtime_dir();
    let start = Instant::now();
    let mut child = Command::new(env!("CARGO_BIN_EXE_pinhole"))
        .arg("info")
        .arg(&file)
        .env("XDG_RUNTIME_DIR", &xdg)
        .env_remove("RUST_LOG")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap();
    let pid = child.id() as libc::pid_t;
    let mut status = 0;
    // SAFETY: rusage is plain data, for which all zeroes is a valid value.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    loop {
        // SAFETY: waits for our own child, writing into locals that outlive the call.
        let r = unsafe { libc::wait4(pid, &mut status, libc::WNOHANG, &mut usage) };
        if r == pid {
            break;
        }
        assert!(r == 0, "wait4: {}", std::io::Error::last_os_error());
        // Far past the limit the caller checks: end a hang rather than wait for it.
        if start.elapsed() > TIME_LIMIT * 30 {
            let _ = child.kill();
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let elapsed = start.elapsed();
    let code = if libc::WIFEXITED(status) {
        libc::WEXITSTATUS(status)
    } else {
        -1
    };
    println!(
        "LAUNCHED {code} {} {}",
        elapsed.as_micros(),
        usage.ru_maxrss
    );
}

fn corpus_dir() -> PathBuf {
    root().join("tests").join("bad-input")
}

fn files_in(dir: &Path) -> BTreeSet<String> {
    std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap())
        .filter(|e| e.file_type().unwrap().is_file())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| !NOT_ENTRIES.contains(&n.as_str()))
        .collect()
}

/// The manifest and the folder hold the same files.
fn check_coverage(dir: &Path, entries: &[Entry]) {
    let listed: BTreeSet<String> = entries.iter().map(|e| e.file.clone()).collect();
    assert_eq!(listed.len(), entries.len(), "a file is listed twice");
    let present = files_in(dir);
    let unlisted: Vec<_> = present.difference(&listed).collect();
    let missing: Vec<_> = listed.difference(&present).collect();
    assert!(
        unlisted.is_empty() && missing.is_empty(),
        "{}: files without a manifest row: {unlisted:?}; rows without a file: {missing:?}",
        dir.display()
    );
}

/// What the message must contain for the location column.
fn location_text(e: &Entry) -> String {
    if e.location == "-" {
        format!("{}: ", e.file)
    } else {
        e.location.clone()
    }
}

/// Limits every run must keep, whatever its outcome.
fn check_limits(name: &str, r: &Run, failures: &mut Vec<String>) {
    if r.stderr.contains("panicked") {
        failures.push(format!("{name}: panicked:\n{}", r.stderr));
    }
    if r.elapsed > TIME_LIMIT {
        failures.push(format!(
            "{name}: took {:?} (limit {TIME_LIMIT:?})",
            r.elapsed
        ));
    }
    if r.max_rss_kb > RSS_LIMIT_KB {
        failures.push(format!(
            "{name}: peak RSS {} kB (limit {RSS_LIMIT_KB} kB)",
            r.max_rss_kb
        ));
    }
}

#[test]
fn every_bad_file_fails_cleanly_with_its_location_and_problem() {
    let dir = corpus_dir();
    let entries = manifest(&dir);
    check_coverage(&dir, &entries);
    assert!(entries.len() >= 30, "only {} corpus files", entries.len());
    let mut failures = Vec::new();
    let (mut slowest, mut largest) = (Duration::ZERO, 0);
    for e in &entries {
        // Relative to the repository root, as a user would type it; the message echoes it.
        let r = run(&Path::new("tests").join("bad-input").join(&e.file));
        slowest = slowest.max(r.elapsed);
        largest = largest.max(r.max_rss_kb);
        check_limits(&e.file, &r, &mut failures);
        let err = r.stderr.lines().find(|l| l.starts_with("error: "));
        match (r.code, err) {
            (Some(1), Some(line)) => {
                for (what, want) in [
                    ("file name", e.file.clone()),
                    ("location", location_text(e)),
                    ("problem", e.problem.clone()),
                ] {
                    if !line.contains(&want) {
                        failures.push(format!("{}: the {what} `{want}` is not in: {line}", e.file));
                    }
                }
            }
            (code, _) => failures.push(format!(
                "{}: exit code {code:?}, expected 1 with an `error:` line; stderr:\n{}",
                e.file, r.stderr
            )),
        }
    }
    eprintln!(
        "{} corpus files; slowest run {slowest:?}, largest peak RSS {largest} kB",
        entries.len()
    );
    assert!(failures.is_empty(), "\n{}", failures.join("\n"));
}

#[test]
fn warning_only_files_load_and_say_why() {
    let dir = corpus_dir().join("warn-only");
    let entries = manifest(&dir);
    check_coverage(&dir, &entries);
    let mut failures = Vec::new();
    for e in &entries {
        let r = run(&Path::new("tests/bad-input/warn-only").join(&e.file));
        check_limits(&e.file, &r, &mut failures);
        if r.code != Some(0) {
            failures.push(format!(
                "{}: exit code {:?}, expected 0; stderr:\n{}",
                e.file, r.code, r.stderr
            ));
            continue;
        }
        let found = r
            .stderr
            .lines()
            .any(|l| l.contains("WARN") && l.contains(&location_text(e)) && l.contains(&e.problem));
        if !found {
            failures.push(format!(
                "{}: no warning with `{}` and `{}` in:\n{}",
                e.file,
                location_text(e),
                e.problem,
                r.stderr
            ));
        }
    }
    assert!(failures.is_empty(), "\n{}", failures.join("\n"));
}

/// Issue 12's inputs, generated in a temporary folder (some are large, or sparse), each run
/// through `pinhole info` with its time and peak RSS measured as above.
mod issue_12 {
    use super::*;
    use std::io::Write;

    /// Peak RSS bound for the large inputs: the binary (about 10 MB), plus for a text file the
    /// file itself held in memory (1 byte per input byte), plus 40 MB of slack.
    fn rss_bound_kb(held_bytes: u64) -> i64 {
        (held_bytes / 1000) as i64 + 50_000
    }

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("pinhole-issue12-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn error_line(r: &Run) -> String {
        r.stderr
            .lines()
            .find(|l| l.starts_with("error: "))
            .unwrap_or_else(|| panic!("no error line in:\n{}", r.stderr))
            .to_string()
    }

    fn report(name: &str, r: &Run) {
        eprintln!(
            "{name}: exit {:?}, {:?}, peak RSS {} kB",
            r.code, r.elapsed, r.max_rss_kb
        );
    }

    #[test]
    fn gzip_padding_is_not_inflated() {
        use flate2::{Compression, write::GzEncoder};
        let d = dir("gz");
        let path = d.join("padded.ply.gz");
        let body = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n";
        let member = |data: &[u8]| {
            let mut e = GzEncoder::new(Vec::new(), Compression::best());
            e.write_all(data).unwrap();
            e.finish().unwrap()
        };
        // Concatenated gzip members are one stream: 1024 of a MiB of zeros inflate to 1 GiB.
        let zeros = member(&vec![0u8; 1 << 20]);
        let mut f = std::fs::File::create(&path).unwrap();
        f.write_all(&member(body.as_bytes())).unwrap();
        for _ in 0..1024 {
            f.write_all(&zeros).unwrap();
        }
        drop(f);
        let r = run(&path);
        report("1 GiB of gzip padding", &r);
        assert_eq!(r.code, Some(0), "{}", r.stderr);
        assert!(
            r.stderr.contains("padded.ply.gz:14")
                && r.stderr.contains("text after the last element is ignored"),
            "{}",
            r.stderr
        );
        assert!(
            r.max_rss_kb < rss_bound_kb(0),
            "peak RSS {} kB",
            r.max_rss_kb
        );
        assert!(r.elapsed < TIME_LIMIT, "{:?}", r.elapsed);
        // The binary twin: the padding follows the last face's bytes.
        let bin = d.join("padded-bin.ply.gz");
        let mut data = body
            .replace("ascii", "binary_little_endian")
            .split("end_header\n")
            .next()
            .unwrap()
            .to_string()
            .into_bytes();
        data.extend_from_slice(b"end_header\n");
        for v in [[0f32, 0., 0.], [1., 0., 0.], [0., 1., 0.]] {
            for c in v {
                data.extend_from_slice(&c.to_le_bytes());
            }
        }
        data.push(3);
        for i in 0i32..3 {
            data.extend_from_slice(&i.to_le_bytes());
        }
        let mut f = std::fs::File::create(&bin).unwrap();
        f.write_all(&member(&data)).unwrap();
        for _ in 0..1024 {
            f.write_all(&zeros).unwrap();
        }
        drop(f);
        let r = run(&bin);
        report("1 GiB of gzip padding, binary", &r);
        assert_eq!(r.code, Some(0), "{}", r.stderr);
        assert!(r.stderr.contains("not inflated further"), "{}", r.stderr);
        assert!(
            r.max_rss_kb < rss_bound_kb(0),
            "peak RSS {} kB",
            r.max_rss_kb
        );
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn ten_million_obj_faces_are_refused_before_parsing() {
        let d = dir("obj-faces");
        let path = d.join("faces.obj");
        let mut f = std::io::BufWriter::new(std::fs::File::create(&path).unwrap());
        f.write_all(b"v 0 0 0\n").unwrap();
        for _ in 0..10_000_000 {
            f.write_all(b"f 1 1 1\n").unwrap();
        }
        drop(f);
        let size = std::fs::metadata(&path).unwrap().len();
        let r = run(&path);
        report("10 M faces `f 1 1 1`", &r);
        assert_eq!(r.code, Some(1), "{}", r.stderr);
        let e = error_line(&r);
        assert!(
            e.contains("faces.obj: 10000000 faces")
                && e.contains("134217728-byte storage buffer limit"),
            "{e}"
        );
        assert!(
            r.max_rss_kb < rss_bound_kb(size),
            "peak RSS {} kB",
            r.max_rss_kb
        );
        assert!(r.elapsed < TIME_LIMIT * 3, "{:?}", r.elapsed);
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_sparse_obj_is_refused_at_its_first_zero() {
        let d = dir("sparse");
        let path = d.join("sparse.obj");
        let f = std::fs::File::create(&path).unwrap();
        f.set_len(2 << 30).unwrap();
        drop(f);
        let r = run(&path);
        report("2 GB sparse OBJ", &r);
        assert_eq!(r.code, Some(1), "{}", r.stderr);
        let e = error_line(&r);
        assert!(e.contains("sparse.obj: byte 0: a NUL byte"), "{e}");
        assert!(
            r.max_rss_kb < rss_bound_kb(0),
            "peak RSS {} kB",
            r.max_rss_kb
        );
        assert!(r.elapsed < TIME_LIMIT, "{:?}", r.elapsed);
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn an_obj_of_degenerate_triangles_is_an_error() {
        let d = dir("degenerate");
        let path = d.join("flat.obj");
        std::fs::write(
            &path,
            "v 0 0 0\nv 1 0 0\nv 2 0 0\nf 1 2 3\nf 1 1 2\nf 3 3 3\n",
        )
        .unwrap();
        let r = run(&path);
        assert_eq!(r.code, Some(1), "{}", r.stderr);
        let e = error_line(&r);
        assert!(
            e.contains("flat.obj: the scene has no shapes to render: all 3 of its triangles")
                && e.contains("degenerate")
                && e.contains("the first at ")
                && e.contains("flat.obj:4"),
            "{e}"
        );
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn ply_tristrips_are_read() {
        let d = dir("strips");
        let path = d.join("strip.ply");
        std::fs::write(
            &path,
            "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\nelement tristrips 1\nproperty list int int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n1 1 0\n4 0 1 2 3\n",
        )
        .unwrap();
        let r = run(&path);
        assert_eq!(r.code, Some(0), "{}", r.stderr);
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn includes_out_of_the_folder_are_refused() {
        let d = dir("include");
        std::fs::write(
            d.join("secret.ray"),
            format!("{}\n", "root:x:0:0:".repeat(20)),
        )
        .unwrap();
        let sub = d.join("scene");
        std::fs::create_dir_all(&sub).unwrap();
        let path = sub.join("top.ray");
        std::fs::write(&path, "#ray_file ../secret.ray\n").unwrap();
        let r = run(&path);
        assert_eq!(r.code, Some(1), "{}", r.stderr);
        let e = error_line(&r);
        assert!(
            e.contains("top.ray:1: #ray_file `../secret.ray`")
                && e.contains("outside the scene's folder")
                && !e.contains("root:x"),
            "{e}"
        );
        let _ = std::fs::remove_dir_all(&d);
    }
}
