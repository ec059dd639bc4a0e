//! The CPU load generator of `resync bench jitter --load`: SCHED_OTHER busy loops pinned to
//! chosen cores, stopped on drop.

use controller::rtsys::{self, RtRequest};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// SCHED_OTHER busy loops pinned to `cpus`, stopped on drop.
pub(super) struct Load {
    stop: Arc<AtomicBool>,
    threads: Vec<std::thread::JoinHandle<()>>,
    pub(super) cpus: Vec<usize>,
}

impl Load {
    pub(super) fn start(cpus: &[usize]) -> anyhow::Result<Load> {
        let stop = Arc::new(AtomicBool::new(false));
        let mut threads = Vec::new();
        for &cpu in cpus {
            let stop = stop.clone();
            threads.push(
                std::thread::Builder::new()
                    .name(format!("bench-load-{cpu}"))
                    .spawn(move || {
                        let r = rtsys::apply(&RtRequest {
                            priority: 0,
                            mlockall: false,
                            cpu: Some(cpu),
                        });
                        if r.affinity.is_refused() {
                            eprintln!("load: pinning to CPU {cpu} {}", r.affinity);
                        }
                        let mut x = 1u64;
                        while !stop.load(Ordering::Relaxed) {
                            for _ in 0..1000 {
                                x = std::hint::black_box(x.wrapping_mul(6364136223846793005) + 1);
                            }
                        }
                    })?,
            );
        }
        Ok(Load {
            stop,
            threads,
            cpus: cpus.to_vec(),
        })
    }
}

impl Drop for Load {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}
