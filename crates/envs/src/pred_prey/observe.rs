//! What the predators see (local window) and what the mixer sees (whole-grid state).
//!
//! Both are binary images with [`N_CHANNELS`] channels — 0: live agent (including the
//! observer), 1: prey, 2: reserved (always 0) — flattened as (row, col, channel), i.e.
//! the value of channel `c` at window cell `(r, q)` sits at `(r · width + q) · 3 + c`.

use super::{Occupant, PredPrey, N_CHANNELS};

/// Channel of live agents.
pub const AGENT_CHANNEL: usize = 0;
/// Channel of live prey.
pub const PREY_CHANNEL: usize = 1;

fn channel(o: Occupant) -> Option<usize> {
    match o {
        Occupant::Empty => None,
        Occupant::Agent(_) => Some(AGENT_CHANNEL),
        Occupant::Prey(_) => Some(PREY_CHANNEL),
    }
}

impl PredPrey {
    /// The `(2h+1) × (2h+1) × 3` window centred on `agent`; cells outside the grid are 0.
    /// A frozen agent sees all zeros (and, being off the grid, is invisible to others).
    pub(super) fn write_obs(&self, agent: usize, out: &mut [f32]) {
        out.fill(0.0);
        if self.frozen[agent] {
            return;
        }
        let h = self.cfg.obs_half_width;
        let width = 2 * h + 1;
        let centre = self.agents[agent];
        for wr in 0..width {
            // Grid row of window row `wr`, skipped when above or below the grid.
            let Some(row) = (centre.row + wr).checked_sub(h) else {
                continue;
            };
            if row >= self.grid.rows() {
                break;
            }
            for wc in 0..width {
                let Some(col) = (centre.col + wc).checked_sub(h) else {
                    continue;
                };
                if col >= self.grid.cols() {
                    break;
                }
                if let Some(c) = channel(self.grid.get(super::Pos::new(row, col))) {
                    out[(wr * width + wc) * N_CHANNELS + c] = 1.0;
                }
            }
        }
    }

    /// The whole `rows × cols × 3` grid, same channels and flattening as the observation.
    pub(super) fn write_state(&self, out: &mut [f32]) {
        out.fill(0.0);
        let cols = self.grid.cols();
        let mut mark = |p: super::Pos, c: usize| out[(p.row * cols + p.col) * N_CHANNELS + c] = 1.0;
        for (i, &p) in self.agents.iter().enumerate() {
            if !self.frozen[i] {
                mark(p, AGENT_CHANNEL);
            }
        }
        for (j, &p) in self.prey.iter().enumerate() {
            if !self.captured[j] {
                mark(p, PREY_CHANNEL);
            }
        }
    }
}
