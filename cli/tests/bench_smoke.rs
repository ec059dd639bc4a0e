//! `resync bench jitter`, `resync bench rtt` and `resync bench mesh` write well-formed results.
//! Behaviour only: the keys are there and the numbers finite; no timing is asserted
//! (benchmarks, not tests).
//!
//! The benches spin SCHED_FIFO threads on the same core at the same priority; run
//! concurrently they would starve each other (FIFO does not preempt within a priority): each
//! holds `one_at_a_time`.
use resync_tests::one_at_a_time;
use std::process::Command;

fn finite(v: &serde_json::Value, path: &str) -> f64 {
    let mut x = v;
    for k in path.split('.') {
        x = &x[k];
    }
    let f = x
        .as_f64()
        .unwrap_or_else(|| panic!("{path} is not a number: {x}"));
    assert!(f.is_finite(), "{path} = {f}");
    f
}

#[test]
fn bench_jitter_writes_jitter_json() {
    let _one = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_resync"))
        .args([
            "bench",
            "jitter",
            "--duration",
            "0.2",
            "--block-s",
            "0.1",
            "--out",
        ])
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(dir.path().join("jitter.json")).unwrap();
    let j: serde_json::Value = serde_json::from_str(&text).unwrap();
    for k in ["p50_us", "p99_us", "p999_us", "max_us", "samples"] {
        finite(&j, &format!("resync.{k}"));
        finite(&j, &format!("resync_full.wake.{k}"));
    }
    assert!(finite(&j, "resync.samples") >= 150.0);
    assert!(finite(&j, "resync.p50_us") <= finite(&j, "resync.p99_us"));
    assert!(finite(&j, "resync.p99_us") <= finite(&j, "resync.max_us"));
    for k in [
        "compute.p99_us",
        "jitter.p99_us",
        "overruns",
        "bursts.longest_run_of_short",
    ] {
        finite(&j, &format!("resync.{k}"));
    }
    // Not asked for: present and null.
    assert!(j.get("cyclictest").is_some_and(|v| v.is_null()));
    assert!(j.get("ratio_p99").is_some_and(|v| v.is_null()));
    assert!(dir.path().join("jitter.png").exists());
    // Two blocks of 0.1 s, the rows' order rotating; each row's and block's steal time read.
    assert_eq!(j["blocks"], 2);
    let blocks = j["per_block"].as_array().expect("per_block");
    assert_eq!(blocks.len(), 2);
    assert_eq!(blocks[0]["order"], serde_json::json!(["empty", "full"]));
    assert_eq!(blocks[1]["order"], serde_json::json!(["full", "empty"]));
    for b in blocks {
        assert!(finite(b, "steal.steal_ms") >= 0.0);
        assert!(finite(b, "steal_cpu.steal_ms") >= 0.0);
        for row in ["empty", "full"] {
            finite(b, &format!("{row}.p999_us"));
            assert!(finite(b, &format!("{row}.steal.steal_ms")) >= 0.0);
        }
    }
    assert!(finite(&j, "steal.steal_ms") >= 0.0);
    assert!(
        j.get("monitor").is_some_and(|v| v.is_null()),
        "--vs-monitor not asked"
    );
}

#[test]
fn bench_jitter_vs_monitor_compares_the_full_cycle_with_a_scraped_monitor() {
    let _one = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_resync"))
        .args(["bench", "jitter", "--duration", "0.2", "--block-s", "0.1"])
        .args(["--vs-monitor", "--out"])
        .arg(dir.path())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("jitter.json")).unwrap())
            .unwrap();
    // One invocation, interleaved: every block runs the full cycle with and without.
    let blocks = j["per_block"].as_array().expect("per_block");
    assert_eq!(
        blocks[0]["order"],
        serde_json::json!(["empty", "full", "full_monitored"])
    );
    assert_eq!(
        blocks[1]["order"],
        serde_json::json!(["full", "full_monitored", "empty"])
    );
    for k in [
        "ratio_wake_p99",
        "ratio_cycle_p99",
        "wake_p99_us.with",
        "cycle_p99_us.without",
    ] {
        finite(&j, &format!("monitor.{k}"));
    }
    // The scraper's first request of each block is answered before it looks at its stop flag.
    assert!(finite(&j, "monitor.scrapes.ok") >= 2.0);
    assert_eq!(finite(&j, "monitor.scrapes.failed"), 0.0);
    assert_eq!(finite(&j, "monitor.full_monitored.law_steps"), 200.0);
    assert!(
        stdout.contains("with --monitor scraped every 100 ms"),
        "{stdout}"
    );
}

#[test]
fn bench_rtt_writes_rtt_json() {
    let _one = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_resync"))
        .args(["bench", "rtt", "--count", "300", "--out"])
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(dir.path().join("rtt.json")).unwrap();
    let j: serde_json::Value = serde_json::from_str(&text).unwrap();
    for side in ["baseline", "sil"] {
        for k in ["p50_us", "p99_us", "p999_us", "max_us"] {
            assert!(finite(&j, &format!("{side}.{k}")) > 0.0);
        }
        assert!(finite(&j, &format!("{side}.samples")) >= 100.0, "{side}");
    }
    finite(&j, "ratio_p99");
    assert!(dir.path().join("rtt.png").exists());
}

#[test]
fn bench_mesh_writes_both_series() {
    let _one = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_resync"))
        .args([
            "bench",
            "mesh",
            "--seconds",
            "1",
            "--rate-hz",
            "1000",
            "--out",
        ])
        .arg(dir.path())
        .env_remove("ZENOH_RUNTIME")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(dir.path().join("bench-mesh.json")).unwrap();
    let j: serde_json::Value = serde_json::from_str(&text).unwrap();
    for side in ["zenoh", "udp"] {
        assert!(finite(&j, &format!("{side}.sent")) > 0.0, "{side}");
        assert!(finite(&j, &format!("{side}.received")) > 0.0, "{side}");
        assert!(
            finite(&j, &format!("{side}.latency.samples")) > 0.0,
            "{side}"
        );
        for k in ["p50_us", "p99_us", "max_us"] {
            finite(&j, &format!("{side}.latency.{k}"));
        }
    }
    // A's cycle on every row, the exchange's two and none, and the ratios to none.
    for row in ["zenoh", "udp", "none"] {
        for h in ["wake", "compute"] {
            let n = finite(&j, &format!("{row}.cycle.{h}.samples"));
            assert!(n >= 1000.0, "{row} {h}: {n} cycles");
            assert!(finite(&j, &format!("{row}.cycle.{h}.p99_us")) >= 0.0);
        }
    }
    for side in ["zenoh", "udp"] {
        assert!(finite(&j, &format!("cycle_ratio_vs_none.compute_p99.{side}")) > 0.0);
    }
    // The mesh's own counters: what A published, B received on A's key.
    assert!(finite(&j, "mesh.a.published") > 0.0);
    assert!(finite(&j, "mesh.b.received.resync/bench-mesh/a/state.delivered") > 0.0);
    // The runtime the binary set for Zenoh, and its threads counted.
    assert!(j["zenoh_runtime"]
        .as_str()
        .is_some_and(|s| s.contains("handover")));
    assert!(j["zenoh_threads"]["app"].as_u64().is_some_and(|n| n >= 1));
}
