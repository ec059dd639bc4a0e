//! The progress bar (issue 12, item 19), through the real binary: none when stderr is not a
//! terminal (a pipe here), one when it is (a pseudo-terminal from util-linux `script`).

use std::process::{Command, Output, Stdio};

/// What a bar leaves on stderr: carriage returns and ANSI escapes (redraws), the bar's brackets
/// and its `eta`.
fn has_bar_characters(stderr: &str) -> bool {
    stderr.contains('\r')
        || stderr.contains('\u{1b}')
        || stderr.contains("eta ")
        || stderr.contains("t=")
        || stderr.contains("[=")
        || stderr.contains("[>")
}

fn piped(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_resync"))
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .output()
        .unwrap()
}

#[test]
fn sim_and_lockstep_sil_draw_no_bar_when_stderr_is_not_a_terminal() {
    let dir = tempfile::tempdir().unwrap();
    for cmd in ["sim", "sil"] {
        let out = dir.path().join(cmd);
        let out = out.to_str().unwrap();
        let mut args = vec![cmd, "--duration", "1", "--no-plots", "--out", out];
        if cmd == "sil" {
            args.extend(["--mode", "lockstep"]);
        }
        let o = piped(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.success(), "{cmd}: {err}");
        assert!(
            !has_bar_characters(&err),
            "{cmd} drew a bar on a pipe: {err:?}"
        );
    }
}

#[test]
fn sim_draws_a_bar_on_a_terminal() {
    if Command::new("script").arg("--version").output().is_err() {
        eprintln!("skipped: no `script` (util-linux) to give the run a terminal");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let cmdline = format!(
        "{} sim --duration 2 --no-plots --out {}",
        env!("CARGO_BIN_EXE_resync"),
        dir.path().join("run").display()
    );
    // `script -qefc CMD /dev/null`: CMD on a new pseudo-terminal, its output copied to ours.
    let o = Command::new("script")
        .args(["-qefc", &cmdline, "/dev/null"])
        .stdin(Stdio::null())
        .output()
        .unwrap();
    let tty = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{tty}");
    assert!(tty.contains("sim t="), "no bar on the terminal: {tty:?}");
    assert!(has_bar_characters(&tty));
}
