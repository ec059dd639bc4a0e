//! `resync frame`: encode → decode round trips through the real binary, exit code 1 with the
//! reason on stderr for malformed input, and `listen` on loopback.

use std::io::Write;
use std::net::UdpSocket;
use std::process::{Command, Output, Stdio};

use serde_json::Value;

fn resync(args: &[&str], stdin: &[u8]) -> Output {
    let mut child = Command::new(env!("CARGO_BIN_EXE_resync"))
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    child.stdin.take().unwrap().write_all(stdin).unwrap();
    child.wait_with_output().unwrap()
}

fn encode(args: &[&str]) -> Vec<u8> {
    let mut a = vec!["frame", "encode"];
    a.extend_from_slice(args);
    let out = resync(&a, b"");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out.stdout
}

fn decode(format: &str, bytes: &[u8]) -> Value {
    let out = resync(&["frame", "decode", "--format", format, "-"], bytes);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn opal_asyncip_round_trip() {
    let bytes = encode(&[
        "--format",
        "opal-asyncip",
        "--seq",
        "42",
        "--dev-id",
        "-3",
        "--values",
        "1,-2.5,60,nan",
    ]);
    assert_eq!(bytes.len(), 8 + 4 * 8);
    assert_eq!(bytes[..8], [0xfd, 0xff, 42, 0, 0, 0, 32, 0]);
    let v = decode("opal-asyncip", &bytes);
    assert_eq!(v["format"], "opal-asyncip");
    assert_eq!(v["dev_id"], -3);
    assert_eq!(v["msg_id"], 42);
    assert_eq!(v["msg_len"], 32);
    assert_eq!(v["values"], serde_json::json!([1.0, -2.5, 60.0, "NaN"]));
}

#[test]
fn villas_round_trip_with_timestamp() {
    let bytes = encode(&[
        "--format",
        "villas-binary",
        "--seq",
        "7",
        "--dev-id",
        "3",
        "--ts-sec",
        "5",
        "--ts-nsec",
        "250",
        "--values",
        "-1.5,2",
    ]);
    assert_eq!(bytes.len(), 16 + 8);
    let v = decode("villas-binary", &bytes);
    let m = &v["messages"][0];
    assert_eq!(v["messages"].as_array().unwrap().len(), 1);
    assert_eq!(m["version"], 2);
    assert_eq!(m["type"], 0);
    assert_eq!(m["source_index"], 3);
    assert_eq!(m["length"], 2);
    assert_eq!(m["sequence"], 7);
    assert_eq!(
        (m["ts_sec"].clone(), m["ts_nsec"].clone()),
        (5.into(), 250.into())
    );
    assert_eq!(m["values"], serde_json::json!([-1.5, 2.0]));
}

#[test]
fn villas_golden_two_messages_from_file() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../opalrt/golden/villas_2msg.bin"
    );
    let out = resync(&["frame", "decode", "--format", "villas-binary", path], b"");
    assert!(out.status.success());
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    let seqs: Vec<u64> = v["messages"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m["sequence"].as_u64().unwrap())
        .collect();
    assert_eq!(seqs, [7, 8]);
}

#[test]
fn raw_round_trip() {
    let bytes = encode(&["--format", "raw-f32-be", "--seq", "0", "--values", "1,-2.5"]);
    assert_eq!(bytes, [0x3f, 0x80, 0, 0, 0xc0, 0x20, 0, 0]);
    let v = decode("raw-f32-be", &bytes);
    assert_eq!(v["values"], serde_json::json!([1.0, -2.5]));
    // The signal map fixes the count: 3 expected, 2 present.
    let out = resync(
        &["frame", "decode", "--format", "raw-f32-be", "--values", "3"],
        &bytes,
    );
    assert_eq!(out.status.code(), Some(1));
}

#[test]
fn malformed_exits_1_with_reason_on_stderr() {
    let mut bytes = encode(&["--format", "opal-asyncip", "--seq", "1", "--values", "1,2"]);
    bytes.pop();
    let out = resync(&["frame", "decode", "--format", "opal-asyncip"], &bytes);
    assert_eq!(out.status.code(), Some(1));
    assert!(out.stdout.is_empty());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("length mismatch: 23 bytes, header declares 24"),
        "{err}"
    );

    let mut v = encode(&["--format", "villas-binary", "--seq", "1", "--values", "1"]);
    v[0] = 0x10;
    let out = resync(&["frame", "decode", "--format", "villas-binary"], &v);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("bad version 1"));

    let out = resync(&["frame", "decode", "--format", "opal"], b"");
    assert_ne!(out.status.code(), Some(0), "unknown format refused");
}

#[test]
fn decode_refuses_values_over_the_limit_and_oversized_input() {
    // Refused before anything is allocated for them (it used to abort on a 800 GB allocation).
    let out = resync(
        &[
            "frame",
            "decode",
            "--format",
            "opal-asyncip",
            "--values",
            "99999999999",
        ],
        b"",
    );
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("at most 64 values"), "{err}");
    // More than one datagram can hold, from a file: refused, naming the limit.
    let dir = tempfile::tempdir().unwrap();
    let big = dir.path().join("big.bin");
    std::fs::write(&big, vec![0u8; 70_000]).unwrap();
    let out = resync(
        &["frame", "decode", "--format", "raw", big.to_str().unwrap()],
        b"",
    );
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("65507 bytes"), "{err}");
}

#[test]
fn listen_prints_frames_and_stats() {
    // Reserve a free loopback port, release it, and let `listen` bind it.
    let addr = resync_tests::free_port().to_string();
    let mut child = Command::new(env!("CARGO_BIN_EXE_resync"))
        .args([
            "frame",
            "listen",
            "--bind",
            &addr,
            "--format",
            "opal-asyncip",
            "--count",
            "3",
        ])
        .args(["--duration-s", "20"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
    let good = encode(&["--format", "opal-asyncip", "--seq", "5", "--values", "1"]);
    let later = encode(&["--format", "opal-asyncip", "--seq", "7", "--values", "2"]);
    // `listen` prints its banner on stderr once bound: send after reading it. It stops at 3
    // datagrams (or after --duration-s, so a lost datagram cannot hang the test).
    let mut stderr = child.stderr.take().unwrap();
    let mut banner = [0u8; 9];
    std::io::Read::read_exact(&mut stderr, &mut banner).unwrap();
    assert_eq!(&banner, b"listening");
    tx.send_to(&good, &addr).unwrap();
    tx.send_to(&good[..5], &addr).unwrap();
    tx.send_to(&later, &addr).unwrap();
    let mut stdout = String::new();
    std::io::Read::read_to_string(&mut child.stdout.take().unwrap(), &mut stdout).unwrap();
    assert!(child.wait().unwrap().success());
    let lines: Vec<Value> = stdout
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 4, "{stdout}");
    assert_eq!(lines[0]["frame"]["msg_id"], 5);
    assert_eq!(lines[0]["newest"], true);
    assert_eq!(lines[0]["src"], tx.local_addr().unwrap().to_string());
    assert!(lines[0]["t_unix_ns"].as_u64().unwrap() > 0);
    assert_eq!(lines[1]["reason"], "truncated");
    assert_eq!(lines[2]["frame"]["values"], serde_json::json!([2.0]));
    let s = &lines[3]["stats"];
    assert_eq!(s["datagrams"], 3);
    assert_eq!(s["received_ok"], 2);
    assert_eq!(s["malformed"]["truncated"], 1);
    assert_eq!(s["seq"]["lost"], 1);
}
