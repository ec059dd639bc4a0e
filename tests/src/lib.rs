//! End-to-end tests live in `tests/tests/`; this crate holds what several of them read.

use std::path::Path;

/// The time `t` (first column) of the last row of `dir/timeseries.csv`: where the run's law
/// time ended.
pub fn last_row_t(dir: &Path) -> f64 {
    let csv = std::fs::read_to_string(dir.join("timeseries.csv")).unwrap();
    let last = csv.lines().last().unwrap();
    last.split(',').next().unwrap().parse().unwrap()
}
