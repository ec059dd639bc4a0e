//! One period of the plant: ū = u + μ(t) (eq 5+) through `set_rates`, then `advance`, or through
//! the actuation [`DelayLine`](plant_model::actuation::DelayLine) when faults are configured.

use crate::Emulator;

impl Emulator {
    /// ū = u + μ(t) (eq 5+), `set_rates`, advance one period. The DGs of a port whose rates
    /// are zero by command (sync / fail-safe) get u = 0 (ū = μ); those of a port whose
    /// watchdog tripped get ū = 0, the secondary input open (in lockstep no port advancing is
    /// tripped: its frame for the period re-armed it). Returns
    /// false if the plant diverged (error kept in the report). Cost: O(ports + DGs), then one
    /// period of RK4 steps.
    pub(crate) fn step(&mut self) -> bool {
        let t = self.time();
        self.attack.eval(t, &mut self.buf.mu);
        let advanced = if let Some(line) = self.line.as_mut() {
            // Lockstep through the delay line (one port: `open` refuses faults with per-DG
            // links): this frame (zero rates for fail-safe) joins the line, which integrates
            // the period with whatever has arrived.
            let (zero, seq) = self
                .ports
                .first()
                .map_or((true, None), |p| (p.zero_cmd || p.tripped, p.last_seq));
            if zero {
                self.buf.u.iter_mut().for_each(|u| *u = (0.0, 0.0));
            }
            line.offer(self.k, seq.unwrap_or(0), &self.buf.u);
            line.advance(&mut self.plant, self.k, &self.buf.mu)
        } else {
            let b = &mut self.buf;
            for port in &self.ports {
                for i in port.dgs.clone() {
                    (b.u_f[i], b.u_v[i]) = if port.tripped {
                        // The model-side watchdog opens the DG's secondary input: ū = 0, its
                        // setpoints hold (primary droop), and nothing injected into that
                        // input reaches it either.
                        (0.0, 0.0)
                    } else if port.zero_cmd {
                        (b.mu[i].0, b.mu[i].1)
                    } else {
                        (b.u[i].0 + b.mu[i].0, b.u[i].1 + b.mu[i].1)
                    };
                }
            }
            self.plant.set_rates(&b.u_f, &b.u_v);
            self.plant.advance(self.cfg.period_s)
        };
        match advanced {
            Ok(()) => {
                self.k += 1;
                true
            }
            Err(e) => {
                self.report.plant_error = Some(format!("at t = {t} s: {e}"));
                false
            }
        }
    }
}
