//! The constant-deceleration oracle of the grid: with the simulator's truth (the lead's braking
//! onset, every collision), the ego holds its speed until the lead brakes and then brakes at one
//! constant deceleration to a stop; per (case, seed) the search over [`ORACLE_DECELS_MPS2`] keeps
//! the gentlest deceleration with no collision, or, when every front-safe one is hit from
//! behind, the one with the slowest rear impact. Its rear collisions show how many of the grid's
//! are avoidable by the choice of braking at all.

use anyhow::Result;
use gvf_baselines::Command;
use gvf_sim::{CollisionKind, EgoCommand, World};

use super::cases::{Case, CaseGroup, GRID_BRAKE_AT_S};

/// The decelerations searched, m/s² (0.25 to 9 in steps of 0.25; the ego's layer brakes at
/// most at its own limit).
pub const ORACLE_DECELS_MPS2: [f64; 36] = {
    let mut d = [0.0; 36];
    let mut i = 0;
    while i < 36 {
        d[i] = 0.25 * (i + 1) as f64;
        i += 1;
    }
    d
};

/// The oracle's outcome on one (case, seed).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OracleOutcome {
    /// The deceleration chosen, m/s² (NaN if every one hit the lead).
    pub decel_mps2: f64,
    /// Whether even the chosen one was hit from behind.
    pub rear_collision: bool,
    /// Its rear impact speed, m/s, when hit.
    pub rear_impact_mps: Option<f64>,
    /// Whether every deceleration hit the lead.
    pub front_collision: bool,
}

/// One run at `decel_mps2`: the collision, if any, and the rear impact speed.
fn run_at(case: &Case, seed: u64, decel_mps2: f64) -> Result<(Option<CollisionKind>, Option<f64>)> {
    let spec = case.spec()?;
    let mut world = World::new(&spec, seed);
    let lag_s = world.params().ego_lag_tau_s;
    let cruise_mps = world.ego().speed_mps;
    let brake_at_us = (GRID_BRAKE_AT_S * 1e6) as i64;
    loop {
        let ego = world.ego();
        let cmd = if world.time_us() < brake_at_us {
            EgoCommand::TargetSpeed(cruise_mps)
        } else {
            EgoCommand::from_controller(Command::AccelMps2(-decel_mps2), ego.speed_mps, lag_s)
        };
        let step = world.step(cmd);
        if let Some(c) = step.collision {
            let t = world.truth();
            let impact = t.rear.map(|r| r.speed_mps - t.ego_speed_mps);
            return Ok((Some(c), impact.filter(|_| c == CollisionKind::Rear)));
        }
        if step.done {
            return Ok((None, None));
        }
    }
}

/// The oracle on one grid (case, seed).
pub fn oracle(case: &Case, seed: u64) -> Result<OracleOutcome> {
    debug_assert_eq!(case.group, CaseGroup::Grid);
    let mut best: Option<OracleOutcome> = None;
    for &d in &ORACLE_DECELS_MPS2 {
        match run_at(case, seed, d)? {
            (Some(CollisionKind::Front), _) => continue,
            (None, _) => {
                return Ok(OracleOutcome {
                    decel_mps2: d,
                    rear_collision: false,
                    rear_impact_mps: None,
                    front_collision: false,
                })
            }
            (Some(CollisionKind::Rear), impact) => {
                let slower = match (best.and_then(|b| b.rear_impact_mps), impact) {
                    (Some(b), Some(i)) => i < b,
                    (None, _) => best.is_none(),
                    (Some(_), None) => false,
                };
                if slower {
                    best = Some(OracleOutcome {
                        decel_mps2: d,
                        rear_collision: true,
                        rear_impact_mps: impact,
                        front_collision: false,
                    });
                }
            }
        }
    }
    Ok(best.unwrap_or(OracleOutcome {
        decel_mps2: f64::NAN,
        rear_collision: false,
        rear_impact_mps: None,
        front_collision: true,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiments::cases::build_cases;

    #[test]
    fn the_oracle_avoids_the_front_and_an_attentive_rear_driver() {
        let cases = build_cases(false, 1, 1);
        let case = cases
            .iter()
            .find(|c| c.id == "grid-50kmh-7mps2-attentive")
            .unwrap();
        let o = oracle(case, 1).unwrap();
        assert!(!o.front_collision && !o.rear_collision, "{o:?}");
        // The gentlest collision-free braking: the next gentler one collides (here: the lead;
        // braking as gently as it can, the ego ends close behind it).
        let gentler = o.decel_mps2 - 0.25;
        assert!(gentler > 0.0, "{o:?}");
        assert_eq!(
            run_at(case, 1, gentler).unwrap().0,
            Some(CollisionKind::Front)
        );
        assert_eq!(ORACLE_DECELS_MPS2[0], 0.25);
        assert_eq!(ORACLE_DECELS_MPS2[35], 9.0);
    }
}
