//! cyclictest (Debian's rt-tests) as the jitter bench's baseline: finding or installing it,
//! running it with the same period, priority, core and mlockall as resync, and parsing its
//! `--json` output.

use super::stats::Percentiles;
use super::JitterArgs;
use std::path::Path;
use std::process::Command;

/// cyclictest's result: its latency histogram (1 µs buckets) and summary.
pub(super) struct CyclicRun {
    /// (latency µs, count)
    pub(super) buckets: Vec<(u64, u64)>,
    pub(super) stats: Percentiles,
    pub(super) cmdline: String,
}

/// Finds cyclictest, installing Debian's rt-tests when it is missing. Err: why it cannot run.
fn ensure_cyclictest() -> Result<(), String> {
    let present = || {
        Command::new("cyclictest")
            .arg("--help")
            .output()
            .map(|_| ())
            .is_ok()
    };
    if present() {
        return Ok(());
    }
    eprintln!("cyclictest not found: installing Debian's rt-tests (apt-get install -y rt-tests)");
    if !controller::rtsys::is_root() {
        return Err(
            "cyclictest is not installed and installing rt-tests needs root \
                    (run `sudo apt-get install rt-tests` once)"
                .into(),
        );
    }
    let install = || {
        Command::new("apt-get")
            .args(["install", "-y", "-qq", "rt-tests"])
            .status()
            .map(|s| s.success())
            .unwrap_or(false)
    };
    if !install() {
        eprintln!("apt-get install failed; running apt-get update and retrying");
        let _ = Command::new("apt-get").args(["update", "-qq"]).status();
        if !install() {
            return Err(
                "apt-get install -y rt-tests failed (no apt-get, no network or no \
                        Debian registry): install cyclictest by hand"
                    .into(),
            );
        }
    }
    if present() {
        eprintln!("rt-tests installed");
        Ok(())
    } else {
        Err("rt-tests installed but no cyclictest on PATH".into())
    }
}

/// Runs cyclictest for `loops` cycles with the same period, priority, core and mlockall.
pub(super) fn run_cyclictest(a: &JitterArgs, loops: u64, out: &Path) -> Result<CyclicRun, String> {
    ensure_cyclictest()?;
    let json_path = out.join("cyclictest.json");
    let hist_max_us = 100_000u64.max(u64::from(a.period_us) * 10);
    let args: Vec<String> = vec![
        "-m".into(),
        "-p".into(),
        a.priority.to_string(),
        "-a".into(),
        a.cpu.to_string(),
        "-t".into(),
        "1".into(),
        "-i".into(),
        a.period_us.to_string(),
        "-l".into(),
        loops.to_string(),
        "-q".into(),
        "-h".into(),
        hist_max_us.to_string(),
        format!("--json={}", json_path.display()),
    ];
    let cmdline = format!("cyclictest {}", args.join(" "));
    let output = Command::new("cyclictest")
        .args(&args)
        .output()
        .map_err(|e| format!("{cmdline}: {e}"))?;
    if !output.status.success() {
        return Err(format!(
            "{cmdline} failed ({}): {}",
            output.status,
            String::from_utf8_lossy(&output.stderr).trim()
        ));
    }
    let text = std::fs::read_to_string(&json_path).map_err(|e| format!("{json_path:?}: {e}"))?;
    parse_cyclictest_json(&text)
        .map(|(buckets, stats)| CyclicRun {
            buckets,
            stats,
            cmdline,
        })
        .ok_or_else(|| format!("{json_path:?}: not the JSON cyclictest 2.x writes"))
}

/// Parses cyclictest's `--json` file (thread 0): the histogram (µs → count) and `cycles`,
/// `max`. Percentiles are bucket values (1 µs resolution, rounded down as cyclictest counts);
/// latencies above the histogram's range count at `max`.
pub fn parse_cyclictest_json(text: &str) -> Option<(Vec<(u64, u64)>, Percentiles)> {
    let v: serde_json::Value = serde_json::from_str(text).ok()?;
    let t = v.get("thread")?.get("0")?;
    let mut buckets: Vec<(u64, u64)> = t
        .get("histogram")?
        .as_object()?
        .iter()
        .filter_map(|(k, c)| Some((k.parse().ok()?, c.as_u64()?)))
        .collect();
    buckets.sort_unstable();
    let cycles = t.get("cycles")?.as_u64()?;
    let max = t.get("max")?.as_f64()?;
    let stats = bucket_percentiles(&buckets, cycles, max);
    Some((buckets, stats))
}

/// Percentiles of a 1 µs histogram (`buckets` sorted by latency) of `cycles` samples whose
/// largest was `max` µs: bucket values, rounded down as cyclictest counts; a quantile past the
/// histogram's samples (latencies above its range) is `max`.
fn bucket_percentiles(buckets: &[(u64, u64)], cycles: u64, max: f64) -> Percentiles {
    let at = |q: f64| {
        let want = (q * cycles as f64).ceil() as u64;
        let mut cum = 0;
        for &(v, c) in buckets {
            cum += c;
            if cum >= want.max(1) {
                return v as f64;
            }
        }
        max
    };
    Percentiles {
        p50_us: at(0.5),
        p99_us: at(0.99),
        p999_us: at(0.999),
        max_us: max,
        samples: cycles,
    }
}

/// cyclictest's runs of every block added up: one histogram, the sum of the cycles, the largest
/// maximum.
#[derive(Default)]
pub(super) struct CyclicTotal {
    buckets: std::collections::BTreeMap<u64, u64>,
    cycles: u64,
    max_us: f64,
    /// The last run's command line.
    pub(super) cmdline: String,
}

impl CyclicTotal {
    /// Adds one block's run.
    pub(super) fn add(&mut self, r: &CyclicRun) {
        for &(v, c) in &r.buckets {
            *self.buckets.entry(v).or_default() += c;
        }
        self.cycles += r.stats.samples;
        self.max_us = self.max_us.max(r.stats.max_us);
        self.cmdline.clone_from(&r.cmdline);
    }

    /// Whether no run was added.
    pub(super) fn is_empty(&self) -> bool {
        self.cycles == 0
    }

    /// (latency µs, count), by latency.
    pub(super) fn buckets(&self) -> Vec<(u64, u64)> {
        self.buckets.iter().map(|(&v, &c)| (v, c)).collect()
    }

    /// The percentiles of every block's samples together.
    pub(super) fn stats(&self) -> Percentiles {
        bucket_percentiles(&self.buckets(), self.cycles, self.max_us)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cyclictest_json_percentiles() {
        let text = r#"{"thread": {"0": {"histogram": {"4": 50, "5": 40, "9": 9, "300": 1},
            "cycles": 100, "min": 4, "max": 300, "avg": 6.0}}}"#;
        let (b, p) = parse_cyclictest_json(text).unwrap();
        assert_eq!(b.len(), 4);
        assert_eq!(
            (p.p50_us, p.p99_us, p.p999_us, p.max_us),
            (4.0, 9.0, 300.0, 300.0)
        );
        assert_eq!(p.samples, 100);
        assert!(parse_cyclictest_json("{}").is_none());
    }

    #[test]
    fn blocks_add_up_to_one_histogram() {
        let run = |buckets: Vec<(u64, u64)>, max: f64| {
            let cycles = buckets.iter().map(|b| b.1).sum();
            CyclicRun {
                stats: bucket_percentiles(&buckets, cycles, max),
                buckets,
                cmdline: "cyclictest".into(),
            }
        };
        let mut total = CyclicTotal::default();
        assert!(total.is_empty());
        total.add(&run(vec![(4, 50), (5, 40)], 5.0));
        total.add(&run(vec![(5, 9), (300, 1)], 300.0));
        assert_eq!(total.buckets(), vec![(4, 50), (5, 49), (300, 1)]);
        let p = total.stats();
        assert_eq!((p.p50_us, p.p99_us, p.p999_us), (4.0, 5.0, 300.0));
        assert_eq!((p.max_us, p.samples), (300.0, 100));
    }
}
