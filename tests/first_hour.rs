//! A newcomer's first hour (issue 16): what the README promises matches the binary,
//! and a command whose reader goes away ends quietly.

mod common;
use common::*;
use std::process::{Command, Stdio};

/// Runs `palpate args` with its stdout a pipe whose reading end is already closed,
/// as `palpate ... | head -0` does, and returns the exit status and stderr.
fn with_closed_stdout(args: &[&str]) -> (std::process::ExitStatus, String) {
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let out = Command::new(env!("CARGO_BIN_EXE_palpate"))
        .args(args)
        .current_dir(root())
        .stdout(writer)
        .stderr(Stdio::piped())
        .output()
        .unwrap();
    (
        out.status,
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn a_closed_stdout_ends_every_printing_command_with_exit_0() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("s.mcap");
    let o = palpate(&[
        "simulate",
        "--scene",
        "launch_configs/scenes/box_demo.yaml",
        "--steps",
        "20",
        "--record",
        rec.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rec = rec.to_str().unwrap();
    let mesh = "launch_configs/meshes/seed_blob.msh";
    for args in [
        vec!["mesh", "info", mesh],
        vec!["mesh", "info", mesh, "--json"],
        vec!["mcap", "info", rec],
        vec!["replay", rec, "--verify"],
        vec![
            "simulate",
            "--scene",
            "launch_configs/scenes/box_demo.yaml",
            "--steps",
            "5",
        ],
    ] {
        let (status, stderr) = with_closed_stdout(&args);
        assert_eq!(
            status.code(),
            Some(0),
            "palpate {}: {status}, stderr: {stderr}",
            args.join(" ")
        );
        assert!(
            !stderr.contains("panicked") && !stderr.contains("Broken pipe"),
            "palpate {}: {stderr}",
            args.join(" ")
        );
    }
}

/// The long options that `palpate ARGS --help` lists.
fn options(args: &[&str]) -> Vec<String> {
    let mut a = args.to_vec();
    a.push("--help");
    let o = palpate(&a);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout).into_owned();
    // An option is listed on a line of its own: `  -x, --name <V>` or `      --name`.
    let mut opts: Vec<String> = text
        .lines()
        .filter_map(|l| {
            let l = l.trim_start();
            let l = match l.strip_prefix('-') {
                Some(r) if !r.starts_with('-') => r.split_once(", ")?.1,
                _ => l,
            };
            let name = l.split([' ', '=', '<']).next()?;
            (name.starts_with("--") && name.len() > 2).then(|| name.to_string())
        })
        .filter(|w| w != "--help" && w != "--version")
        .collect();
    opts.sort();
    opts.dedup();
    opts
}

/// Every option of every command is in the README's table of commands, in the row
/// of that command, and every option that row names exists.
#[test]
fn the_readme_command_table_matches_help() {
    let readme = std::fs::read_to_string(root().join("README.md")).unwrap();
    let row = |cmd: &str| -> String {
        let start = format!("| `palpate {cmd}");
        readme
            .lines()
            .find(|l| l.starts_with(&start))
            .unwrap_or_else(|| panic!("README's command table has no row for `palpate {cmd}`"))
            .to_string()
    };
    let commands: &[&[&str]] = &[
        &["serve"],
        &["simulate"],
        &["replay"],
        &["render"],
        &["bench"],
        &["mcap", "info"],
        &["mcap", "recover"],
        &["mcap", "export"],
        &["mesh", "info"],
        &["mesh", "convert"],
        &["mesh", "generate"],
        &["mesh", "from-image"],
    ];
    for cmd in commands {
        let r = row(&cmd.join(" "));
        let listed = options(cmd);
        for o in &listed {
            assert!(
                r.contains(o.as_str()),
                "README's row for `palpate {}` lacks {o}: {r}",
                cmd.join(" ")
            );
        }
        let cell = r.split(" | ").next().unwrap();
        for w in cell.split(|c: char| !(c.is_ascii_alphanumeric() || c == '-')) {
            if w.starts_with("--") && w.len() > 2 {
                assert!(
                    listed.iter().any(|o| o == w),
                    "README's row for `palpate {}` names {w}, which --help does not list",
                    cmd.join(" ")
                );
            }
        }
    }
    // The serve section's synopsis names the service mappings --help accepts.
    let help = String::from_utf8_lossy(&palpate(&["serve", "--help"]).stdout).into_owned();
    for m in ["cyclone", "enhanced", "basic"] {
        assert!(help.contains(m), "serve --help lacks {m}");
        assert!(
            readme.contains(&format!("`{m}`")),
            "README does not describe --service-mapping {m}"
        );
    }
}

/// The README says how to put `palpate` on PATH before any command assumes it.
#[test]
fn the_readme_says_how_to_install() {
    let readme = std::fs::read_to_string(root().join("README.md")).unwrap();
    let install = readme
        .find("cargo install --path .")
        .expect("README lacks `cargo install --path .`");
    let first_use = readme.find("palpate serve").unwrap();
    assert!(
        install < first_use,
        "the install step comes after the first `palpate serve`"
    );
}

#[test]
fn a_missing_file_is_named_once_with_its_cause_once() {
    for args in [
        &["mesh", "info", "no/such/organ.msh"][..],
        &["simulate", "--scene", "no/such/scene.yaml", "--steps", "1"][..],
    ] {
        let out = palpate(args);
        assert!(!out.status.success(), "{args:?}");
        let e = String::from_utf8_lossy(&out.stderr);
        assert_eq!(e.matches("no/such/").count(), 1, "{args:?}: {e}");
        assert_eq!(
            e.matches("No such file or directory").count(),
            1,
            "{args:?}: {e}"
        );
    }
}
