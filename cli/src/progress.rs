//! The progress bar of a long run (indicatif), on stderr, drawn only when stderr is a terminal:
//! a run whose stderr goes to a file or a pipe prints no bar at all (not even a hidden one's
//! escape codes). `sim`, `sil`, `run` and `soak` count controller steps; the benches count their
//! runs (blocks × rows, or the cells of a map).

use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal;

/// Steps between two updates of a step bar (it redraws at most ~20 times a second anyway).
pub const EVERY: u64 = 100;

/// `Some(bar)` of `len` with `template` when `tty`, else `None`.
fn make(tty: bool, len: u64, template: &str) -> Option<ProgressBar> {
    if !tty {
        return None;
    }
    let b = ProgressBar::new(len);
    if let Ok(style) = ProgressStyle::with_template(template) {
        b.set_style(style.progress_chars("=> "));
    }
    Some(b)
}

/// Whether stderr is a terminal (the bars' condition).
fn stderr_is_tty() -> bool {
    std::io::stderr().is_terminal()
}

/// The template of a bar over controller steps labelled `what`; its message is the law time.
fn steps_template(what: &str) -> String {
    format!("{{spinner}} {what} t={{msg}} [{{bar:40}}] {{percent}}% eta {{eta}}")
}

/// The template of a bar over a bench's runs labelled `what`; its message says which run.
fn runs_template(what: &str) -> String {
    format!("{{spinner}} {what} [{{bar:30}}] {{pos}}/{{len}} {{msg}} eta {{eta}}")
}

/// A bar over `steps` controller steps labelled `what` (`sim`, `sil`, …), or `None` when
/// stderr is not a terminal.
pub fn bar(what: &str, steps: u64) -> Option<ProgressBar> {
    make(stderr_is_tty(), steps, &steps_template(what))
}

/// A bar over a bench's `runs` runs labelled `what` (`bench rtt`, …), or `None` when stderr is
/// not a terminal; [`runs_step`] moves it.
pub fn runs(what: &str, runs: u64) -> Option<ProgressBar> {
    make(stderr_is_tty(), runs, &runs_template(what))
}

/// Moves `bar` to step `k` at law time `t` (every [`EVERY`] steps).
pub fn update(bar: &Option<ProgressBar>, k: u64, t: f64) {
    if let Some(b) = bar {
        if k % EVERY == 0 {
            b.set_position(k);
            b.set_message(format!("{t:.1}s"));
        }
    }
}

/// Shows `what` as the run in hand of a bench bar.
pub fn runs_step(bar: &Option<ProgressBar>, what: &str) {
    if let Some(b) = bar {
        b.set_message(what.to_owned());
    }
}

/// Counts one run of a bench bar done.
pub fn runs_done(bar: &Option<ProgressBar>) {
    if let Some(b) = bar {
        b.inc(1);
    }
}

/// Prints `line` on stderr: above the bar when there is one (the bar redrawn below it), plain
/// otherwise.
pub fn note(bar: &Option<ProgressBar>, line: &str) {
    match bar {
        Some(b) => b.suspend(|| eprintln!("{line}")),
        None => eprintln!("{line}"),
    }
}

/// Removes `bar` from the terminal (the run is over).
pub fn finish(bar: Option<ProgressBar>) {
    if let Some(b) = bar {
        b.finish_and_clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use indicatif::ProgressDrawTarget;

    /// A bar as a terminal gets it, drawn nowhere (the test's own stderr may be a terminal).
    fn quiet(template: &str, len: u64) -> Option<ProgressBar> {
        let b = make(true, len, template);
        if let Some(b) = &b {
            b.set_draw_target(ProgressDrawTarget::hidden());
        }
        b
    }

    #[test]
    fn no_bar_off_a_terminal_and_one_on_it() {
        assert!(make(false, 10, &steps_template("sim")).is_none());
        let b = quiet(&steps_template("sim"), 10).expect("a terminal gets a bar");
        assert_eq!(b.length(), Some(10));
    }

    #[test]
    fn templates_are_valid_and_name_the_command() {
        for t in [steps_template("sil"), runs_template("bench rtt")] {
            assert!(ProgressStyle::with_template(&t).is_ok(), "{t}");
        }
        assert!(steps_template("soak").contains(" soak t="));
        assert!(runs_template("bench jitter").contains(" bench jitter ["));
    }

    #[test]
    fn a_step_bar_moves_every_100_steps() {
        let bar = quiet(&steps_template("sim"), 1000);
        update(&bar, 150, 0.15);
        assert_eq!(bar.as_ref().map(ProgressBar::position), Some(0));
        update(&bar, 200, 0.2);
        assert_eq!(bar.as_ref().map(ProgressBar::position), Some(200));
        let runs = quiet(&runs_template("bench"), 3);
        runs_done(&runs);
        assert_eq!(runs.as_ref().map(ProgressBar::position), Some(1));
    }
}
