//! Compiles `opalrt/c/test_wire.c` (with `resync_wire.h`) using the machine's C compiler
//! (gcc, or `$CC`), runs it on the golden vectors the Rust codec emitted, and decodes the
//! frames the C side wrote. Skips, saying so, only if no compiler is found.

mod common {
    pub mod golden_frames;
}
use std::path::PathBuf;
use std::process::Command;

use common::golden_frames::golden_dir;
use hil_bridge::signals::SignalMaps;
use hil_bridge::wire::Format;

fn compiler() -> Option<String> {
    let candidates = [
        std::env::var("CC").ok(),
        Some("gcc".into()),
        Some("cc".into()),
    ];
    candidates.into_iter().flatten().find(|c| {
        Command::new(c)
            .arg("--version")
            .output()
            .is_ok_and(|o| o.status.success())
    })
}

/// A fresh directory under target/ (CARGO_TARGET_TMPDIR) for this test's artefacts.
fn work_dir() -> PathBuf {
    let dir =
        PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("c_header-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn c_header_against_rust_codec() {
    let Some(cc) = compiler() else {
        println!("SKIPPED c_header_against_rust_codec: no C compiler (gcc, cc or $CC) found");
        return;
    };
    let c_dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../opalrt/c");
    let dir = work_dir();
    let exe = dir.join("test_wire");
    let out = Command::new(&cc)
        .args([
            "-std=c99",
            "-Wall",
            "-Wextra",
            "-Werror",
            "-pedantic",
            "-O2",
            "-I",
        ])
        .arg(&c_dir)
        .arg(c_dir.join("test_wire.c"))
        .arg("-o")
        .arg(&exe)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{cc} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let run = Command::new(&exe)
        .arg(golden_dir())
        .arg(&dir)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&run.stdout);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "C test failed:\n{stdout}\n{stderr}");
    assert!(stdout.contains(" passed, 0 failed"), "{stdout}");
    println!("C side: {}", stdout.trim());

    // The Rust side decodes what C emitted, slot by slot through the default maps.
    let maps = SignalMaps::default_for(2);
    let p2c = std::fs::read(dir.join("c_p2c_2dg.bin")).unwrap();
    let mut v = [0.0; 64];
    let h = Format::OpalAsyncIp.decode(&p2c, &mut v).unwrap();
    assert_eq!((h.seq, h.source, h.count), (Some(1000), 5, 15));
    let layout = maps.plant_layout();
    assert_eq!(layout.seq(&v), 1000);
    assert_eq!(layout.t_sim(&v), Some(0.1));
    assert_eq!(layout.echo_seq(&v), Some(999));
    let names = ["omega", "v_od", "p", "q", "omega_n", "v_n"];
    for k in 1..=2usize {
        for (s, name) in names.iter().enumerate() {
            let slot = maps
                .plant_to_controller()
                .slot_of(&format!("dg{k}.{name}"))
                .unwrap();
            assert_eq!(v[slot], 100.0 * k as f64 + s as f64 + 0.5, "dg{k}.{name}");
        }
        let m = layout.dg[k - 1].read(&v);
        assert_eq!(m.v_n, 100.0 * k as f64 + 5.5);
    }

    let c2p = std::fs::read(dir.join("c_c2p_2dg.bin")).unwrap();
    let h = Format::OpalAsyncIp.decode(&c2p, &mut v).unwrap();
    assert_eq!((h.seq, h.source, h.count), (Some((-5i32) as u32), 6, 7));
    let c = maps.controller_layout();
    let mut expect = [0.0; 7];
    c.write(
        &mut expect,
        7,
        Some(1000),
        1.0,
        &[(-0.01, 0.02), (-0.02, 0.04)],
    );
    assert_eq!(v[..7], expect);
    let _ = std::fs::remove_dir_all(&dir);
}
