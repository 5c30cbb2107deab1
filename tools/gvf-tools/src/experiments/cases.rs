//! The experiment cases: the paper's two scenarios, the speed × lead
//! deceleration × rear-driver grid, rear-approach danger runs and the
//! long stop-and-go / random drives for false rear warnings.

use anyhow::Result;
use gvf_sim::scenario::kmh;
use gvf_sim::ScenarioSpec;

/// What a case is for (selects the summary it feeds).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum CaseGroup {
    /// `emergency-stop` / `follow-and-stop` at 100 km/h (Fig. 4).
    Paper,
    /// The speed × deceleration × rear-driver grid.
    Grid,
    /// A fast vehicle closing from behind (rear-warning lead time).
    RearApproach,
    /// Long drives counted for false rear warnings.
    FalseWarning,
}

impl CaseGroup {
    pub fn name(self) -> &'static str {
        match self {
            CaseGroup::Paper => "paper",
            CaseGroup::Grid => "grid",
            CaseGroup::RearApproach => "rear-approach",
            CaseGroup::FalseWarning => "false-warning",
        }
    }
}

/// One simulated scenario with its parameters (run once per controller
/// and seed).
#[derive(Debug, Clone)]
pub struct Case {
    /// Stable id used in tables and file names.
    pub id: String,
    pub group: CaseGroup,
    pub scenario: &'static str,
    /// `key=value` overrides of the scenario parameters.
    pub params: Vec<(String, String)>,
    pub seeds: Vec<u64>,
    /// Grid coordinates (for the CSV).
    pub ego_kmh: f64,
    pub lead_decel_mps2: f64,
    pub rear_driver: &'static str,
}

impl Case {
    /// The simulator's scenario spec.
    pub fn spec(&self) -> Result<ScenarioSpec> {
        let mut s = ScenarioSpec::named(self.scenario)?;
        for (k, v) in &self.params {
            s.set(k, v)?;
        }
        Ok(s)
    }
}

fn kv(k: &str, v: f64) -> (String, String) {
    (k.to_string(), format!("{v}"))
}

/// Grid axes.
pub const GRID_SPEEDS_KMH: [f64; 6] = [30.0, 50.0, 70.0, 90.0, 110.0, 130.0];
pub const GRID_DECELS_MPS2: [f64; 4] = [2.0, 4.5, 7.0, 9.0];
pub const REAR_DRIVERS: [&str; 3] = ["attentive", "slow", "tailgating"];

/// Grid: the lead starts braking at this time, s.
pub const GRID_BRAKE_AT_S: f64 = 10.0;
/// Grid: the lead stands this long before it drives off again, s.
pub const GRID_HOLD_S: f64 = 10.0;

/// Length of a grid episode, s: until the lead (braking at `decel_mps2` from `speed_mps`) has
/// stood for its whole hold, plus 5 s, and at least 35 s. Every controller's stop behind the
/// lead, and what the rear driver does about it, is then inside the episode (a fixed 35 s ended
/// the 130 km/h, 2 m/s² cases 7 s after the lead stopped, before some egos had).
pub fn grid_duration_s(speed_mps: f64, decel_mps2: f64) -> f64 {
    (GRID_BRAKE_AT_S + speed_mps / decel_mps2 + GRID_HOLD_S + 5.0).max(35.0)
}

/// All cases. `reduced` keeps a few (for CI); `seeds` per case from `first_seed` on.
pub fn build_cases(reduced: bool, first_seed: u64, seeds: u64) -> Vec<Case> {
    let (first, n) = (first_seed.max(1), seeds.max(1));
    let seed_list: Vec<u64> = (first..first + n).collect();
    let mut out = Vec::new();
    for scenario in ["emergency-stop", "follow-and-stop"] {
        out.push(Case {
            id: scenario.to_string(),
            group: CaseGroup::Paper,
            scenario,
            params: vec![kv("ego_target_mps", kmh(100.0))],
            seeds: seed_list.clone(),
            ego_kmh: if scenario == "emergency-stop" {
                100.0
            } else {
                80.0
            },
            lead_decel_mps2: 7.0,
            rear_driver: "attentive",
        });
    }
    let (speeds, decels, drivers): (&[f64], &[f64], &[&str]) = if reduced {
        (&[50.0, 110.0], &[4.5, 9.0], &["attentive"])
    } else {
        (&GRID_SPEEDS_KMH, &GRID_DECELS_MPS2, &REAR_DRIVERS)
    };
    for &v_kmh in speeds {
        for &decel in decels {
            for &driver in drivers {
                let v = kmh(v_kmh);
                let target = kmh(v_kmh + 20.0);
                out.push(Case {
                    id: format!("grid-{v_kmh:.0}kmh-{decel}mps2-{driver}"),
                    group: CaseGroup::Grid,
                    scenario: "follow-and-stop",
                    params: vec![
                        kv("ego_speed_mps", v),
                        kv("ego_target_mps", target),
                        kv("lead_speed_mps", v),
                        kv("lead_gap_m", 4.0 + 3.0 * v),
                        kv("lead_decel_mps2", decel),
                        kv("lead_brake_time_s", GRID_BRAKE_AT_S),
                        kv("lead_hold_s", GRID_HOLD_S),
                        kv("rear_speed_mps", v),
                        kv("rear_desired_speed_mps", v * 1.05),
                        ("rear_driver".to_string(), driver.to_string()),
                        kv("duration_s", grid_duration_s(v, decel)),
                    ],
                    seeds: seed_list.clone(),
                    ego_kmh: v_kmh,
                    lead_decel_mps2: decel,
                    rear_driver: driver,
                });
            }
        }
    }
    let rear_drivers: &[&str] = if reduced { &["slow"] } else { &REAR_DRIVERS };
    for &driver in rear_drivers {
        out.push(Case {
            id: format!("rear-approach-{driver}"),
            group: CaseGroup::RearApproach,
            scenario: "rear-approach",
            params: vec![("rear_driver".to_string(), driver.to_string())],
            seeds: seed_list.clone(),
            ego_kmh: 80.0,
            lead_decel_mps2: 0.0,
            rear_driver: driver,
        });
    }
    if !reduced {
        // Long drives, so that "≤ 1 false warning per hour" rests on hours, not minutes:
        // 9 × 10 min per scenario at 3 seeds (3 h in all, less where a collision ends one).
        let long_seeds: Vec<u64> = ((first - 1) * 3 + 1..=(first - 1 + n) * 3).collect();
        for scenario in ["stop-and-go", "random"] {
            out.push(Case {
                id: format!("{scenario}-drive"),
                group: CaseGroup::FalseWarning,
                scenario,
                params: vec![kv("duration_s", 600.0)],
                seeds: long_seeds.clone(),
                ego_kmh: f64::NAN,
                lead_decel_mps2: f64::NAN,
                rear_driver: "mixed",
            });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn full_grid_has_at_least_60_cases_and_every_spec_resolves() {
        let cases = build_cases(false, 1, 3);
        let grid = cases.iter().filter(|c| c.group == CaseGroup::Grid).count();
        assert_eq!(grid, 6 * 4 * 3);
        for c in &cases {
            c.spec().unwrap();
        }
        assert!(build_cases(true, 1, 1).len() < 10);
    }

    #[test]
    fn a_later_seed_block_shares_no_seed_with_the_first() {
        let seeds = |first| {
            build_cases(false, first, 12)
                .into_iter()
                .map(|c| (c.group == CaseGroup::FalseWarning, c.seeds))
                .collect::<Vec<_>>()
        };
        let (tuning, held_out) = (seeds(1), seeds(13));
        for ((long, a), (_, b)) in tuning.iter().zip(&held_out) {
            let n = if *long { 36 } else { 12 };
            assert_eq!((a.len(), b.len()), (n, n));
            assert!(a.iter().all(|s| !b.contains(s)), "{a:?} / {b:?}");
            assert_eq!(b[0], if *long { 37 } else { 13 });
        }
    }

    #[test]
    fn grid_episodes_outlast_the_lead_stop_and_hold() {
        // 130 km/h, 2 m/s²: the lead stops 18.1 s after it starts braking at 10 s.
        let v = kmh(130.0);
        assert!((grid_duration_s(v, 2.0) - (10.0 + v / 2.0 + 10.0 + 5.0)).abs() < 1e-9);
        assert!(grid_duration_s(v, 2.0) > 43.0);
        // Short stops keep the 35 s floor.
        assert_eq!(grid_duration_s(kmh(30.0), 9.0), 35.0);
        for c in build_cases(false, 1, 1)
            .iter()
            .filter(|c| c.group == CaseGroup::Grid)
        {
            let d: f64 = c
                .params
                .iter()
                .find(|(k, _)| k == "duration_s")
                .unwrap()
                .1
                .parse()
                .unwrap();
            let stop_s = GRID_BRAKE_AT_S + kmh(c.ego_kmh) / c.lead_decel_mps2;
            assert!(d >= stop_s + GRID_HOLD_S, "{}: {d} s", c.id);
        }
    }
}
