//! The paper's bands (`docs/law.md`), asserted on a run's summary.

use serde::Serialize;

/// The band v_od must stay in, V.
pub const VOD_BAND_V: (f64, f64) = (327.0, 353.0);

/// Asserts that a run's summary (the `resync::report::Summary` of a run in this process, or
/// its `summary.json` read back) is within the paper's bands: not diverged, `freq_dev_max_hz`
/// at most `freq_dev_max_hz`, v_od within [`VOD_BAND_V`] all along. `what` names the run in
/// the message. The summary is read through its JSON fields, so this kit needs no `resync`.
pub fn assert_bands(summary: &impl Serialize, freq_dev_max_hz: f64, what: &str) {
    let s = serde_json::to_value(summary).expect("a summary serialises");
    let num = |key: &str| {
        s[key]
            .as_f64()
            .unwrap_or_else(|| panic!("{what}: {key} is {} (no figure)", s[key]))
    };
    assert_eq!(
        s["diverged"], false,
        "{what}: diverged: {}",
        s["diverged_reason"]
    );
    let f = num("freq_dev_max_hz");
    assert!(
        f <= freq_dev_max_hz,
        "{what}: freq_dev_max {f} Hz, more than {freq_dev_max_hz} Hz"
    );
    let (lo, hi) = (num("vod_min_v"), num("vod_max_v"));
    assert!(
        lo >= VOD_BAND_V.0 && hi <= VOD_BAND_V.1,
        "{what}: v_od [{lo}, {hi}] V, outside [{}, {}] V",
        VOD_BAND_V.0,
        VOD_BAND_V.1
    );
}
