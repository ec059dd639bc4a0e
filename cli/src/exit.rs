//! What `resync`'s exit status means (the table in `README.md` and `docs/outputs.md`), and
//! printing to a standard output that may be closed.
//!
//! | code | meaning |
//! | --- | --- |
//! | 0 | the run finished its duration (or the command did what it was asked) |
//! | 1 | an error: a refused configuration or input, a file that could not be written |
//! | 2 | a usage error (clap's: an unknown option, a malformed value) |
//! | 3 | the run diverged (it stopped early, `summary.json` says why and when) |
//! | 4 | no plant frame arrived during the run (`summary.json` has `"no_plant_frame": true`) |
//! | 130 | interrupted by SIGINT or SIGTERM; the files are complete up to `covered_s` |
//! | 141 | standard output closed by its reader (`resync … \| head`), quietly, as a program that SIGPIPE ends |

use crate::report::Summary;
use std::process::ExitCode;

/// How a command ended, when it did not fail.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Status {
    /// Exit 0.
    Ok,
    /// Exit 3.
    Diverged,
    /// Exit 4.
    NoPlantFrame,
    /// Exit 130.
    Interrupted,
}

/// A refused configuration or input, a write that failed.
pub const ERROR: u8 = 1;
/// clap's usage errors.
pub const USAGE: u8 = 2;
/// A diverged run.
pub const DIVERGED: u8 = 3;
/// A run that received no plant frame.
pub const NO_PLANT_FRAME: u8 = 4;
/// SIGINT or SIGTERM.
pub const INTERRUPTED: u8 = 130;
/// Standard output closed by its reader.
pub const BROKEN_PIPE: u8 = 141;

impl Status {
    /// The status of a run from its summary: an interrupt first, then a silent plant, then a
    /// divergence.
    pub fn of(s: &Summary) -> Status {
        if s.interrupted {
            Status::Interrupted
        } else if s.no_plant_frame {
            Status::NoPlantFrame
        } else if s.diverged {
            Status::Diverged
        } else {
            Status::Ok
        }
    }

    /// The worse of two statuses (the exit code of a command that made several runs).
    pub fn worst(self, other: Status) -> Status {
        if self.code() >= other.code() {
            self
        } else {
            other
        }
    }

    /// The exit code.
    pub fn code(self) -> u8 {
        match self {
            Status::Ok => 0,
            Status::Diverged => DIVERGED,
            Status::NoPlantFrame => NO_PLANT_FRAME,
            Status::Interrupted => INTERRUPTED,
        }
    }
}

impl From<Status> for ExitCode {
    fn from(s: Status) -> ExitCode {
        ExitCode::from(s.code())
    }
}

/// `println!` that returns the write's error instead of panicking when standard output is
/// closed (`| head -c 10`) or full (`> /dev/full`).
#[macro_export]
macro_rules! outln {
    ($($arg:tt)*) => {{
        use ::std::io::Write as _;
        ::std::writeln!(::std::io::stdout().lock(), $($arg)*).map_err($crate::exit::stdout_error)
    }};
}

/// A failed write to standard output, saying so (its kind kept, for [`is_broken_pipe`]).
pub fn stdout_error(e: std::io::Error) -> std::io::Error {
    std::io::Error::new(e.kind(), format!("writing to standard output: {e}"))
}

/// True when `e` is, or was caused by, a write to a closed pipe: the reader went away, which
/// is no error of ours (`resync … | head`): the command exits quietly.
pub fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
    })
}
