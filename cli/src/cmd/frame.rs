//! `resync frame`: decode, encode and listen to resync datagrams — the tools a lab engineer
//! reaches for when the link does not come up.
//!
//! ```text
//! resync frame decode --format opal-asyncip capture.bin        # JSON on stdout
//! resync frame encode --format opal-asyncip --seq 7 --values 1,2.5,-3 > frame.bin
//! resync frame listen --bind 0.0.0.0:50001 --format villas-binary --count 10
//! ```
//!
//! A malformed datagram given to `decode` prints the reason on stderr and exits 1, and so does
//! input longer than [`MAX_INPUT`] (the largest UDP payload) or a `--values` above the format's
//! limit ([`Format::max_values`]: 64 for opal-asyncip). Non-finite
//! values are printed as the strings `"NaN"`, `"inf"`, `"-inf"` (JSON has no such numbers).

use std::io::{Read, Write};
use std::net::{SocketAddr, UdpSocket};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use anyhow::Context;
use hil_bridge::link::LinkStats;
use hil_bridge::wire::{opal_asyncip, raw, villas, Format, WireError};
use serde_json::{json, Value};

/// The most bytes `frame decode` reads: the largest UDP payload over IPv4 (65 507 bytes).
pub const MAX_INPUT: usize = raw::MAX_DATAGRAM;

/// `resync frame …`
#[derive(clap::Args, Debug)]
pub struct FrameArgs {
    #[command(subcommand)]
    pub cmd: FrameCmd,
}

/// The `frame` subcommands.
#[derive(clap::Subcommand, Debug)]
pub enum FrameCmd {
    /// Decode one datagram (binary, from FILE or stdin) and print it as JSON
    Decode {
        /// opal-asyncip, villas-binary, raw (= raw-f64-le), raw-f32-le, raw-f32-be, raw-f64-be
        #[arg(long)]
        format: Format,
        /// Values expected (raw: the signal map's count; default: size / width). For the
        /// other formats, the most accepted (default: the format's maximum)
        #[arg(long)]
        values: Option<usize>,
        /// File with the datagram; `-` or nothing reads stdin
        file: Option<PathBuf>,
    },
    /// Encode one datagram and write it (binary) to stdout
    Encode {
        /// Wire format (see `decode`)
        #[arg(long)]
        format: Format,
        /// Sequence number (msg_id / sequence); unused by raw
        #[arg(long)]
        seq: u32,
        /// dev_id (opal-asyncip) or source_index (villas-binary, 0..=255)
        #[arg(long, default_value_t = 0, allow_negative_numbers = true)]
        dev_id: i16,
        /// Comma-separated values, e.g. `1,2.5,-3,nan`
        #[arg(long, value_delimiter = ',', allow_hyphen_values = true, num_args = 0..)]
        values: Vec<f64>,
        /// villas-binary timestamp seconds
        #[arg(long, default_value_t = 0)]
        ts_sec: u32,
        /// villas-binary timestamp nanoseconds
        #[arg(long, default_value_t = 0)]
        ts_nsec: u32,
    },
    /// Print each datagram received on ADDR, decoded, as a JSON line; statistics at the end
    Listen {
        /// Local address to bind, e.g. 0.0.0.0:50001
        #[arg(long)]
        bind: SocketAddr,
        /// Wire format (see `decode`)
        #[arg(long)]
        format: Format,
        /// Stop after this many datagrams
        #[arg(long)]
        count: Option<u64>,
        /// Stop after this many seconds
        #[arg(long)]
        duration_s: Option<f64>,
        /// Values expected (see `decode`)
        #[arg(long)]
        values: Option<usize>,
        /// Accept only this sender (others are counted as foreign and not decoded)
        #[arg(long)]
        from: Option<SocketAddr>,
    },
}

/// Run `resync frame …`.
pub fn run(args: &FrameArgs) -> anyhow::Result<()> {
    match &args.cmd {
        FrameCmd::Decode {
            format,
            values,
            file,
        } => decode_cmd(*format, *values, file.as_deref()),
        FrameCmd::Encode {
            format,
            seq,
            dev_id,
            values,
            ts_sec,
            ts_nsec,
        } => encode_cmd(*format, *seq, *dev_id, values, *ts_sec, *ts_nsec),
        FrameCmd::Listen {
            bind,
            format,
            count,
            duration_s,
            values,
            from,
        } => listen_cmd(*bind, *format, *count, *duration_s, *values, *from),
    }
}

fn num(v: f64) -> Value {
    if v.is_finite() {
        json!(v)
    } else if v.is_nan() {
        json!("NaN")
    } else if v > 0.0 {
        json!("inf")
    } else {
        json!("-inf")
    }
}

fn nums(v: &[f64]) -> Value {
    Value::Array(v.iter().copied().map(num).collect())
}

/// Decode `bytes` into the JSON the CLI prints, plus the sequence number (if the format has
/// one in its header; the last message's for villas).
fn decode_json(
    format: Format,
    bytes: &[u8],
    values: Option<usize>,
) -> Result<(Value, Option<u32>), WireError> {
    match format {
        Format::OpalAsyncIp => {
            let p = opal_asyncip::Packet::new_checked(bytes)?;
            let mut out = vec![0.0; values.unwrap_or(opal_asyncip::MAX_VALUES)];
            let r = opal_asyncip::Repr::parse(&p, &mut out)?;
            Ok((
                json!({
                    "format": format.to_string(),
                    "dev_id": r.dev_id,
                    "msg_id": r.msg_id,
                    "msg_len": p.msg_len(),
                    "values": nums(r.values),
                }),
                Some(r.msg_id as u32),
            ))
        }
        Format::VillasBinary => {
            let mut messages = Vec::new();
            let mut seq = None;
            for m in villas::Messages::new(bytes) {
                let m = m?;
                let mut out = vec![0.0; values.unwrap_or(usize::from(m.length()))];
                let r = villas::Repr::parse(&m, &mut out)?;
                seq = Some(r.sequence);
                messages.push(json!({
                    "version": m.version(),
                    "type": m.msg_type(),
                    "source_index": r.source_index,
                    "length": m.length(),
                    "sequence": r.sequence,
                    "ts_sec": r.ts_sec,
                    "ts_nsec": r.ts_nsec,
                    "values": nums(r.values),
                }));
            }
            if messages.is_empty() {
                return Err(WireError::Truncated {
                    needed: villas::HEADER_LEN,
                    got: 0,
                });
            }
            Ok((
                json!({ "format": format.to_string(), "messages": messages }),
                seq,
            ))
        }
        Format::Raw { width, order } => {
            let n = values.unwrap_or(bytes.len() / width.bytes());
            let mut out = vec![0.0; n];
            raw::decode(width, order, bytes, &mut out)?;
            Ok((
                json!({ "format": format.to_string(), "count": n, "values": nums(&out) }),
                None,
            ))
        }
    }
}

fn decode_cmd(
    format: Format,
    values: Option<usize>,
    file: Option<&std::path::Path>,
) -> anyhow::Result<()> {
    check_values(format, values)?;
    let mut bytes = Vec::with_capacity(MAX_INPUT + 1);
    // One byte past the limit tells a datagram of MAX_INPUT bytes from a longer input.
    let limit = MAX_INPUT as u64 + 1;
    let read = match file {
        Some(p) if p.as_os_str() != "-" => std::fs::File::open(p)
            .and_then(|f| f.take(limit).read_to_end(&mut bytes))
            .with_context(|| format!("reading {}", p.display())),
        _ => std::io::stdin()
            .lock()
            .take(limit)
            .read_to_end(&mut bytes)
            .context("reading stdin"),
    };
    read?;
    anyhow::ensure!(
        bytes.len() <= MAX_INPUT,
        "the input is longer than one datagram can be ({MAX_INPUT} bytes, the largest UDP payload)"
    );
    let (v, _) = decode_json(format, &bytes, values)
        .map_err(|e| anyhow::anyhow!("malformed {format} datagram ({} bytes): {e}", bytes.len()))?;
    outln!("{}", serde_json::to_string_pretty(&v)?)?;
    Ok(())
}

/// Refuses a `--values` the format cannot carry (before anything is allocated for it).
fn check_values(format: Format, values: Option<usize>) -> anyhow::Result<()> {
    match values {
        Some(n) if n > format.max_values() => anyhow::bail!(
            "--values {n}: {format} carries at most {} values in a datagram",
            format.max_values()
        ),
        _ => Ok(()),
    }
}

fn encode_cmd(
    format: Format,
    seq: u32,
    dev_id: i16,
    values: &[f64],
    ts_sec: u32,
    ts_nsec: u32,
) -> anyhow::Result<()> {
    let needed = format.buffer_len(values.len()).with_context(|| {
        format!(
            "{} values: more than {format} carries ({})",
            values.len(),
            format.max_values()
        )
    })?;
    let mut buf = vec![0u8; needed];
    let n = match format {
        Format::VillasBinary => {
            let source_index = u8::try_from(dev_id)
                .with_context(|| format!("--dev-id {dev_id}: villas source_index is 0..=255"))?;
            villas::Repr {
                source_index,
                sequence: seq,
                ts_sec,
                ts_nsec,
                values,
            }
            .emit(&mut buf)
        }
        _ => format.encode(seq, dev_id, values, &mut buf),
    }
    .map_err(|e| anyhow::anyhow!("cannot encode: {e}"))?;
    let mut out = std::io::stdout().lock();
    out.write_all(&buf[..n])
        .and_then(|()| out.flush())
        .map_err(crate::exit::stdout_error)?;
    Ok(())
}

fn listen_cmd(
    bind: SocketAddr,
    format: Format,
    count: Option<u64>,
    duration_s: Option<f64>,
    values: Option<usize>,
    from: Option<SocketAddr>,
) -> anyhow::Result<()> {
    check_values(format, values)?;
    let sock = UdpSocket::bind(bind).with_context(|| format!("binding {bind}"))?;
    sock.set_read_timeout(Some(Duration::from_millis(100)))?;
    eprintln!(
        "listening on {} for {format} datagrams{}",
        sock.local_addr()?,
        from.map(|f| format!(" from {f}")).unwrap_or_default()
    );
    let stop = Arc::new(AtomicBool::new(false));
    spawn_ctrl_c(stop.clone());
    let start = Instant::now();
    let deadline = duration_s.map(|s| start + Duration::from_secs_f64(s.max(0.0)));
    let mut stats = LinkStats::default();
    let mut buf = vec![0u8; 65_536];
    let mut out = std::io::stdout().lock();
    while !stop.load(Ordering::Relaxed)
        && !matches!(count, Some(c) if stats.datagrams >= c)
        && !matches!(deadline, Some(d) if Instant::now() >= d)
    {
        let (n, src) = match sock.recv_from(&mut buf) {
            Ok(r) => r,
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock
                        | std::io::ErrorKind::TimedOut
                        | std::io::ErrorKind::Interrupted
                ) =>
            {
                continue
            }
            Err(e) => return Err(e).context("receiving"),
        };
        let t_unix_ns = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64);
        let t_rel_ns = start.elapsed().as_nanos() as u64;
        stats.datagrams += 1;
        let mut line = json!({
            "src": src.to_string(),
            "t_unix_ns": t_unix_ns,
            "t_ns": t_rel_ns,
            "len": n,
        });
        if from.is_some_and(|f| f != src) {
            stats.foreign += 1;
            line["foreign"] = json!(true);
        } else {
            match decode_json(format, &buf[..n], values) {
                Ok((frame, seq)) => {
                    line["newest"] = json!(stats.count_decoded(seq));
                    line["frame"] = frame;
                }
                Err(e) => {
                    stats.count_malformed(&e);
                    line["error"] = json!(e.to_string());
                    line["reason"] = json!(e.kind().name());
                }
            }
        }
        writeln!(out, "{line}").map_err(crate::exit::stdout_error)?;
    }
    writeln!(out, "{}", json!({ "stats": stats })).map_err(crate::exit::stdout_error)?;
    out.flush().map_err(crate::exit::stdout_error)?;
    Ok(())
}

/// Set `stop` on Ctrl-C so `listen` prints its statistics before exiting.
fn spawn_ctrl_c(stop: Arc<AtomicBool>) {
    std::thread::spawn(move || {
        let Ok(rt) = tokio::runtime::Builder::new_current_thread()
            .enable_io()
            .build()
        else {
            return;
        };
        rt.block_on(async {
            if tokio::signal::ctrl_c().await.is_ok() {
                stop.store(true, Ordering::Relaxed);
            }
        });
    });
}
