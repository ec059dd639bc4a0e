//! `session.rec`: a binary record of every datagram in both directions with its timestamp, for
//! `resync replay`. The format is specified in `docs/session-rec.md`; in short, little-endian:
//!
//! ```text
//! header   magic "RSYNREC1" | version u16 | header_len u16 | n_dg u16 | format_len u16
//!          | period_ns u64 | start_unix_ns u64 | start_mono_ns u64 | format (UTF-8)
//! record*  t_ns u64 | direction u8 | len u16 | bytes[len]
//! ```
//!
//! `t_ns` counts from `start_mono_ns` (CLOCK_MONOTONIC at session start). The RT thread copies
//! each datagram into a fixed-size [`Datagram`] (no allocation) and sends it through the
//! telemetry channel; the logger thread writes it with [`RecordWriter`].
use crate::time::Nanos;
use std::io::{self, Read, Write};

/// The first 8 bytes of every session record.
pub const MAGIC: [u8; 8] = *b"RSYNREC1";
/// The format version this build writes and reads.
pub const VERSION: u16 = 1;
/// Fixed part of the header, before the format name.
pub const HEADER_FIXED: usize = 40;
/// Fixed part of a record, before its bytes.
pub const RECORD_FIXED: usize = 11;
/// Longest datagram a [`Datagram`] holds.
pub const MAX_DATAGRAM: usize = 1024;
/// Longest format name.
pub const MAX_FORMAT: usize = 64;

/// Which way a datagram went.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Direction {
    /// A plant frame, received (byte 0).
    PlantToController = 0,
    /// A controller frame, sent (byte 1).
    ControllerToPlant = 1,
}

/// A datagram copy, fixed size so it crosses the telemetry channel without allocation.
#[derive(Clone, Copy)]
pub struct Datagram {
    /// CLOCK_MONOTONIC when it was received or sent.
    pub t: Nanos,
    /// Received from the plant or sent to it.
    pub direction: Direction,
    len: u16,
    buf: [u8; MAX_DATAGRAM],
}

impl Datagram {
    /// Copies `bytes` (at most [`MAX_DATAGRAM`]; longer datagrams are cut, which no wire format
    /// of this project produces). O(len), no allocation.
    #[inline]
    pub fn capture(t: Nanos, direction: Direction, bytes: &[u8]) -> Datagram {
        let n = bytes.len().min(MAX_DATAGRAM);
        let mut buf = [0u8; MAX_DATAGRAM];
        buf[..n].copy_from_slice(&bytes[..n]);
        Datagram {
            t,
            direction,
            len: n as u16,
            buf,
        }
    }

    /// The copied bytes (at most [`MAX_DATAGRAM`]).
    pub fn bytes(&self) -> &[u8] {
        &self.buf[..usize::from(self.len)]
    }
}

impl std::fmt::Debug for Datagram {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Datagram")
            .field("t", &self.t)
            .field("direction", &self.direction)
            .field("len", &self.len)
            .finish()
    }
}

/// The session header.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Header {
    /// The wire format name (`opal-asyncip`, `villas-binary`, `raw`, …).
    pub format: String,
    /// Number of DGs N.
    pub n_dg: u16,
    /// Loop period, ns.
    pub period_ns: u64,
    /// Wall clock at start, ns since the Unix epoch (informative).
    pub start_unix_ns: u64,
    /// CLOCK_MONOTONIC at start; record times count from here.
    pub start_mono_ns: u64,
}

/// One record as read back.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Entry {
    /// ns since `start_mono_ns`.
    pub t_ns: u64,
    /// Received from the plant or sent to it.
    pub direction: Direction,
    /// The datagram as it went on the wire.
    pub bytes: Vec<u8>,
}

/// Why a file is not a readable session record.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The underlying read failed.
    #[error("I/O: {0}")]
    Io(#[from] io::Error),
    /// The first 8 bytes are not [`MAGIC`].
    #[error("not a session record: magic {found:02x?}, expected \"RSYNREC1\"")]
    BadMagic {
        /// The bytes found.
        found: [u8; 8],
    },
    /// A version other than [`VERSION`].
    #[error("session record version {found}; this build reads version {VERSION}")]
    UnsupportedVersion {
        /// The version found.
        found: u16,
    },
    /// The file ends inside the header.
    #[error("truncated header: {got} of {needed} bytes")]
    TruncatedHeader {
        /// Header bytes expected.
        needed: usize,
        /// Header bytes present.
        got: usize,
    },
    /// The header's lengths or format name are inconsistent (the reason given).
    #[error("bad header: {0}")]
    BadHeader(&'static str),
    /// The file ends inside a record.
    #[error("truncated record at byte {offset}: {got} of {needed} bytes")]
    Truncated {
        /// File offset of the record's start.
        offset: u64,
        /// Record bytes expected (fixed part and datagram).
        needed: usize,
        /// Record bytes present.
        got: usize,
    },
    /// A direction byte other than 0 or 1.
    #[error("record at byte {offset}: direction {value} is neither 0 nor 1")]
    BadDirection {
        /// File offset of the record's start.
        offset: u64,
        /// The byte found.
        value: u8,
    },
}

/// Writes a session record. Wrap the file in a `BufWriter`.
pub struct RecordWriter<W: Write> {
    w: W,
    start_mono_ns: u64,
    records: u64,
}

impl<W: Write> RecordWriter<W> {
    /// Writes the header.
    pub fn new(mut w: W, h: &Header) -> io::Result<Self> {
        let fmt = h.format.as_bytes();
        if fmt.len() > MAX_FORMAT {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                "format name longer than 64 bytes",
            ));
        }
        let mut head = [0u8; HEADER_FIXED];
        head[0..8].copy_from_slice(&MAGIC);
        head[8..10].copy_from_slice(&VERSION.to_le_bytes());
        head[10..12].copy_from_slice(&((HEADER_FIXED + fmt.len()) as u16).to_le_bytes());
        head[12..14].copy_from_slice(&h.n_dg.to_le_bytes());
        head[14..16].copy_from_slice(&(fmt.len() as u16).to_le_bytes());
        head[16..24].copy_from_slice(&h.period_ns.to_le_bytes());
        head[24..32].copy_from_slice(&h.start_unix_ns.to_le_bytes());
        head[32..40].copy_from_slice(&h.start_mono_ns.to_le_bytes());
        w.write_all(&head)?;
        w.write_all(fmt)?;
        Ok(RecordWriter {
            w,
            start_mono_ns: h.start_mono_ns,
            records: 0,
        })
    }

    /// Appends one datagram (its time made relative to the session start).
    pub fn write(&mut self, d: &Datagram) -> io::Result<()> {
        self.write_raw(
            d.t.0.saturating_sub(self.start_mono_ns),
            d.direction,
            d.bytes(),
        )
    }

    /// Appends one record with an explicit relative time.
    pub fn write_raw(&mut self, t_ns: u64, direction: Direction, bytes: &[u8]) -> io::Result<()> {
        let len = u16::try_from(bytes.len()).map_err(|_| {
            io::Error::new(io::ErrorKind::InvalidInput, "datagram over 65535 bytes")
        })?;
        let mut head = [0u8; RECORD_FIXED];
        head[0..8].copy_from_slice(&t_ns.to_le_bytes());
        head[8] = direction as u8;
        head[9..11].copy_from_slice(&len.to_le_bytes());
        self.w.write_all(&head)?;
        self.w.write_all(bytes)?;
        self.records += 1;
        Ok(())
    }

    /// Records written so far.
    pub fn records(&self) -> u64 {
        self.records
    }

    /// Flushes and returns the writer.
    pub fn finish(mut self) -> io::Result<W> {
        self.w.flush()?;
        Ok(self.w)
    }
}

/// Reads a session record: the header at [`RecordReader::new`], then the records as an iterator
/// that ends at a clean end of file and yields an error (then stops) at a truncated record.
pub struct RecordReader<R: Read> {
    r: R,
    header: Header,
    offset: u64,
    failed: bool,
}

/// Reads as much of `buf` as the stream has; returns the count (short only at end of file).
fn read_full<R: Read>(r: &mut R, buf: &mut [u8]) -> io::Result<usize> {
    let mut got = 0;
    while got < buf.len() {
        match r.read(&mut buf[got..]) {
            Ok(0) => break,
            Ok(n) => got += n,
            Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(got)
}

impl<R: Read> RecordReader<R> {
    /// Reads and checks the header (magic, version, lengths, UTF-8 format name).
    pub fn new(mut r: R) -> Result<Self, RecordError> {
        let mut head = [0u8; HEADER_FIXED];
        let got = read_full(&mut r, &mut head)?;
        if got >= 8 && head[0..8] != MAGIC {
            return Err(RecordError::BadMagic {
                found: head[0..8].try_into().expect("8 bytes"),
            });
        }
        if got < HEADER_FIXED {
            return Err(RecordError::TruncatedHeader {
                needed: HEADER_FIXED,
                got,
            });
        }
        let u16_at = |i: usize| u16::from_le_bytes([head[i], head[i + 1]]);
        let u64_at = |i: usize| u64::from_le_bytes(head[i..i + 8].try_into().expect("8 bytes"));
        let version = u16_at(8);
        if version != VERSION {
            return Err(RecordError::UnsupportedVersion { found: version });
        }
        let header_len = usize::from(u16_at(10));
        let format_len = usize::from(u16_at(14));
        if format_len > MAX_FORMAT || header_len < HEADER_FIXED + format_len {
            return Err(RecordError::BadHeader("header_len and format_len disagree"));
        }
        // The format name, then any header bytes a later minor revision appended.
        let mut rest = vec![0u8; header_len - HEADER_FIXED];
        let got_rest = read_full(&mut r, &mut rest)?;
        if got_rest < rest.len() {
            return Err(RecordError::TruncatedHeader {
                needed: header_len,
                got: HEADER_FIXED + got_rest,
            });
        }
        let format = std::str::from_utf8(&rest[..format_len])
            .map_err(|_| RecordError::BadHeader("format name is not UTF-8"))?
            .to_owned();
        Ok(RecordReader {
            r,
            header: Header {
                format,
                n_dg: u16_at(12),
                period_ns: u64_at(16),
                start_unix_ns: u64_at(24),
                start_mono_ns: u64_at(32),
            },
            offset: header_len as u64,
            failed: false,
        })
    }

    /// The session header.
    pub fn header(&self) -> &Header {
        &self.header
    }

    fn next_entry(&mut self) -> Result<Option<Entry>, RecordError> {
        let mut head = [0u8; RECORD_FIXED];
        let got = read_full(&mut self.r, &mut head)?;
        if got == 0 {
            return Ok(None);
        }
        if got < RECORD_FIXED {
            return Err(RecordError::Truncated {
                offset: self.offset,
                needed: RECORD_FIXED,
                got,
            });
        }
        let t_ns = u64::from_le_bytes(head[0..8].try_into().expect("8 bytes"));
        let direction = match head[8] {
            0 => Direction::PlantToController,
            1 => Direction::ControllerToPlant,
            value => {
                return Err(RecordError::BadDirection {
                    offset: self.offset,
                    value,
                })
            }
        };
        let len = usize::from(u16::from_le_bytes([head[9], head[10]]));
        let mut bytes = vec![0u8; len];
        let got = read_full(&mut self.r, &mut bytes)?;
        if got < len {
            return Err(RecordError::Truncated {
                offset: self.offset,
                needed: RECORD_FIXED + len,
                got: RECORD_FIXED + got,
            });
        }
        self.offset += (RECORD_FIXED + len) as u64;
        Ok(Some(Entry {
            t_ns,
            direction,
            bytes,
        }))
    }
}

impl<R: Read> Iterator for RecordReader<R> {
    type Item = Result<Entry, RecordError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.failed {
            return None;
        }
        match self.next_entry() {
            Ok(Some(e)) => Some(Ok(e)),
            Ok(None) => None,
            Err(e) => {
                self.failed = true;
                Some(Err(e))
            }
        }
    }
}
