//! `resync opal-map` through the real binary: the sizes of the configured format, its human
//! name, and an address the OP5650 can send to.

use std::process::Command;

fn opal_map(format: &str, local: &str) -> String {
    let dir = tempfile::tempdir().unwrap();
    let lab = dir.path().join("lab.toml");
    std::fs::write(
        &lab,
        format!(
            "scenario = \"paper\"\n[link]\nlocal = \"{local}\"\nremote = \"192.168.10.20:50000\"\n\
             format = {format}\n"
        ),
    )
    .unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_resync"))
        .args(["opal-map", "--config"])
        .arg(&lab)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8(o.stdout).unwrap()
}

#[test]
fn villas_binary_sizes_are_its_datagrams() {
    let out = opal_map("\"villas-binary\"", "0.0.0.0:50001");
    // 16-byte header + 4 bytes per value: 27 and 11 signals for the paper's four DGs.
    assert!(out.contains("27 signals, a 124-byte datagram"), "{out}");
    assert!(out.contains("11 signals, a 60-byte datagram"), "{out}");
    assert!(!out.contains("msg_len"), "{out}");
    assert!(out.contains("format villas-binary"), "{out}");
}

#[test]
fn opal_asyncip_sizes_and_no_debug_names() {
    let out = opal_map("\"opal-asyncip\"", "10.0.0.5:50001");
    assert!(
        out.contains("27 signals, a 224-byte datagram (216 data bytes (msg_len))"),
        "{out}"
    );
    assert!(
        out.contains("OpIPSocketCtrl: remote = 10.0.0.5:50001"),
        "{out}"
    );
    let raw = opal_map(
        "{ raw = { width = \"f32\", order = \"little\" } }",
        "10.0.0.5:50001",
    );
    assert!(raw.contains("format raw-f32-le"), "{raw}");
    assert!(raw.contains("27 signals, a 108-byte datagram"), "{raw}");
    assert!(!raw.contains("Raw {"), "{raw}");
}

#[test]
fn an_unspecified_local_address_is_not_given_as_the_target() {
    let out = opal_map("\"opal-asyncip\"", "0.0.0.0:50001");
    let remote = out
        .lines()
        .find(|l| l.starts_with("OpIPSocketCtrl: remote"))
        .unwrap();
    assert!(
        remote.contains("this controller host's address"),
        "{remote}"
    );
    assert!(remote.contains("port 50001"), "{remote}");
    assert!(
        !remote.starts_with("OpIPSocketCtrl: remote = 0.0.0.0"),
        "{remote}"
    );
}
