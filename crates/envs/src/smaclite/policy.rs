//! Scripted SMAC-lite policies for rollouts, rendering and tests.
//!
//! [`FocusFirePolicy`] is *decentralised*: every agent decides from its own observation and
//! action mask only, so it is a fair scripted baseline next to learned agents.

use super::maps::{MapDims, MapSpec};
use super::{ATTACK_OFFSET, MOVE_EAST, MOVE_NORTH, MOVE_SOUTH, MOVE_WEST, NO_OP, STOP};
use crate::env::Env;
use crate::rollout::Policy;

/// Focus fire: every agent attacks the attackable enemy with the least health
/// (hp + shield, ties to the lowest id); if none is in range, it steps towards the
/// nearest enemy it sees (along the larger offset component), else east, where the
/// enemies spawn; if that move is unavailable, it stops.
///
/// Health is read back from the observation's `hp/hp_max` and `shield/shield_max`
/// features, and all agents see the same values, so agents in range of the same enemies
/// pick the same one.
#[derive(Clone, Debug)]
pub struct FocusFirePolicy {
    dims: MapDims,
    /// `(hp_max, shield_max)` of each enemy.
    health_max: Vec<(f64, f64)>,
    obs: Vec<f32>,
    mask: Vec<bool>,
}

impl FocusFirePolicy {
    /// The policy for `map`'s observation layout.
    #[must_use]
    pub fn new(map: &MapSpec) -> Self {
        let dims = map.dims();
        FocusFirePolicy {
            health_max: (0..dims.n_enemies)
                .map(|j| {
                    let s = map.enemy_type(j).stats();
                    (s.hp, s.shield)
                })
                .collect(),
            obs: vec![0.0; dims.obs_dim],
            mask: vec![false; dims.n_actions],
            dims,
        }
    }

    /// Agent's choice from its observation in `self.obs` and mask in `self.mask`.
    fn choose(&self) -> usize {
        let d = &self.dims;
        if self.mask[NO_OP] {
            return NO_OP;
        }
        let block = |j: usize| &self.obs[4 + j * d.enemy_feats..4 + (j + 1) * d.enemy_feats];
        let mut best: Option<(f64, usize)> = None;
        for j in 0..d.n_enemies {
            if !self.mask[ATTACK_OFFSET + j] {
                continue;
            }
            let b = block(j);
            let (hp_max, shield_max) = self.health_max[j];
            let mut health = f64::from(b[4]) * hp_max;
            if d.shield_bits_enemy == 1 {
                health += f64::from(b[5]) * shield_max;
            }
            // Undo the f32 rounding so equal healths compare equal (ties to the lowest id).
            let health = (health * 1e4).round();
            if best.is_none_or(|(h, _)| health < h) {
                best = Some((health, j));
            }
        }
        if let Some((_, j)) = best {
            return ATTACK_OFFSET + j;
        }
        // Nearest visible enemy: the block's distance feature d/9 is positive.
        let nearest = (0..d.n_enemies)
            .filter(|&j| block(j)[1] > 0.0)
            .min_by(|&a, &b| block(a)[1].total_cmp(&block(b)[1]));
        let preferences = match nearest {
            Some(j) => {
                let (dx, dy) = (block(j)[2], block(j)[3]);
                let horizontal = if dx >= 0.0 { MOVE_EAST } else { MOVE_WEST };
                let vertical = if dy >= 0.0 { MOVE_NORTH } else { MOVE_SOUTH };
                if dx.abs() >= dy.abs() {
                    [horizontal, vertical]
                } else {
                    [vertical, horizontal]
                }
            }
            None => [MOVE_EAST, MOVE_EAST],
        };
        preferences
            .into_iter()
            .find(|&a| self.mask[a])
            .unwrap_or(STOP)
    }
}

impl Policy for FocusFirePolicy {
    /// # Panics
    /// If `env` does not have the map's dimensions.
    fn act(&mut self, env: &dyn Env, actions: &mut [usize]) {
        assert!(
            env.obs_dim() == self.dims.obs_dim && env.n_actions() == self.dims.n_actions,
            "FocusFirePolicy: env has obs_dim {} and n_actions {}, the map has {} and {}",
            env.obs_dim(),
            env.n_actions(),
            self.dims.obs_dim,
            self.dims.n_actions
        );
        for (agent, slot) in actions.iter_mut().enumerate() {
            env.avail_actions_into(agent, &mut self.mask);
            env.obs_into(agent, &mut self.obs);
            *slot = self.choose();
        }
    }
}
