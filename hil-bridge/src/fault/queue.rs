//! The delay queue: a fixed-capacity set of held datagrams per direction, released at their
//! due time in due-then-insertion order. Allocated once; a full queue refuses the datagram.

use crate::wire::Header;

/// Delay-queue entries per direction.
pub const QUEUE_CAPACITY: usize = 64;
/// Most values a frame may carry through the injector (larger frames pass untouched, counted
/// in [`DirStats::oversize`](super::DirStats::oversize)).
pub const FAULT_MAX_VALUES: usize = 256;
/// Most bytes of a datagram the injector holds: the largest frame of [`FAULT_MAX_VALUES`]
/// values in any format (opal-asyncip: 8 + 8·n), with room to spare.
pub const FAULT_MAX_BYTES: usize = 64 + 8 * FAULT_MAX_VALUES;

/// One delayed datagram.
#[derive(Clone, Copy, Debug)]
pub(super) struct Slot {
    due_ns: u64,
    /// Insertion order, to release equal due times in order.
    order: u64,
    /// Its sequence number (tx: the one it is sent with).
    pub(super) seq: u32,
    /// Its header (rx: as decoded, or as damaged).
    pub(super) header: Header,
    /// Values in use.
    pub(super) len: usize,
    /// The values, the first `len` in use.
    pub(super) values: [f64; FAULT_MAX_VALUES],
    /// Bytes of the datagram in use.
    pub(super) blen: usize,
    /// The datagram as it will be delivered (rx) or was offered (tx), the first `blen` in use.
    pub(super) bytes: [u8; FAULT_MAX_BYTES],
}

impl Slot {
    const EMPTY: Slot = Slot {
        due_ns: 0,
        order: 0,
        seq: 0,
        header: Header {
            seq: None,
            count: 0,
            source: 0,
            ts: None,
            messages: 1,
        },
        len: 0,
        values: [0.0; FAULT_MAX_VALUES],
        blen: 0,
        bytes: [0; FAULT_MAX_BYTES],
    };
}

/// A fixed-capacity queue of delayed datagrams (allocated once).
#[derive(Debug)]
pub(super) struct DelayQueue {
    slots: Box<[Slot]>,
    used: usize,
    next_order: u64,
}

impl DelayQueue {
    /// An empty queue of [`QUEUE_CAPACITY`] slots (the one allocation).
    pub(super) fn new() -> DelayQueue {
        DelayQueue {
            slots: vec![Slot::EMPTY; QUEUE_CAPACITY].into_boxed_slice(),
            used: 0,
            next_order: 0,
        }
    }

    /// Queues a copy of the values and the datagram's bytes; false if full. O(values + bytes).
    pub(super) fn push(
        &mut self,
        due_ns: u64,
        seq: u32,
        header: Header,
        values: &[f64],
        bytes: &[u8],
    ) -> bool {
        let Some(slot) = self.slots.get_mut(self.used) else {
            return false;
        };
        let blen = bytes.len().min(FAULT_MAX_BYTES);
        slot.blen = blen;
        slot.bytes[..blen].copy_from_slice(&bytes[..blen]);
        let len = values.len().min(FAULT_MAX_VALUES);
        slot.due_ns = due_ns;
        slot.order = self.next_order;
        slot.seq = seq;
        slot.header = header;
        slot.len = len;
        slot.values[..len].copy_from_slice(&values[..len]);
        self.next_order += 1;
        self.used += 1;
        true
    }

    /// Index of the earliest entry due at `now_ns`. O(capacity).
    pub(super) fn due(&self, now_ns: u64) -> Option<usize> {
        self.slots[..self.used]
            .iter()
            .enumerate()
            .filter(|(_, s)| s.due_ns <= now_ns)
            .min_by_key(|(_, s)| (s.due_ns, s.order))
            .map(|(i, _)| i)
    }

    /// Removes entry `i` (the last takes its place). O(values).
    pub(super) fn take(&mut self, i: usize) -> Slot {
        let s = self.slots[i];
        self.used -= 1;
        self.slots.swap(i, self.used);
        s
    }

    /// Entries in the queue now. O(1).
    pub(super) fn queued(&self) -> u64 {
        self.used as u64
    }
}
