//! Offline experience from LCM event logs, as a real bus log holds it: `point_cloud_t` on
//! SENSOR_POINTS and `ego_state_t` on EGO_STATE (SIM_TRUTH, when present, only marks collisions).
//! Each EGO_STATE closes a tick with the clouds received since the previous one; the ticks go
//! through [`Observer`] (`gvf_core` perception and features); the behaviour action `a_t` is the
//! `applied_target_speed_mps` reported at the next tick (what the speed controller tracked over
//! the step), and `a' ~ pi(. | a_t)` is sampled for each transition. A gap of more than
//! [`MAX_TICK_GAP_US`] or a collision ends an episode; the log's end is a time-limit end (the last
//! tick has no successor and yields no transition).

use std::collections::HashMap;
use std::path::Path;

use gvf_core::cumulant::Cumulant;
use gvf_core::{CloudView, EgoInput, PerceptionParams, SensorKind};
use gvf_sim::sensors::SensorSpec;
use msg_types::channels;
use msg_types::log::{LogEvent, LogReader};
use msg_types::{EgoState, LcmMessage, PointCloud, SimTruth};

use crate::env::ActionPolicies;
use crate::error::{Result, TrainError};
use crate::observe::Observer;
use crate::replay::{ReplayBuffer, Transition};

/// Ticks further apart than this start a new episode.
pub const MAX_TICK_GAP_US: i64 = 150_000;

/// One tick of a log.
#[derive(Debug, Clone, Default)]
pub struct LogTick {
    /// Ego state closing the tick.
    pub ego: EgoState,
    /// Clouds received since the previous tick.
    pub clouds: Vec<PointCloud>,
    /// Simulator truth with the same utime, if the log has it.
    pub truth: Option<SimTruth>,
}

/// Counts of what was read.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LogSummary {
    /// Ticks read.
    pub ticks: u64,
    /// Transitions stored.
    pub transitions: u64,
    /// Episodes (log files, split at gaps and collisions).
    pub episodes: u64,
    /// Terminations (collisions).
    pub terminations: u64,
    /// Clouds whose sensor id was not in the rig (ignored).
    pub unknown_sensor_clouds: u64,
    /// Messages that failed to decode (ignored).
    pub undecodable: u64,
}

fn log_err(path: &Path, reason: impl Into<String>) -> TrainError {
    TrainError::Log {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

/// Read the ticks of one log file.
pub fn read_ticks(path: &Path, summary: &mut LogSummary) -> Result<Vec<LogTick>> {
    let mut reader = LogReader::open(path).map_err(|e| TrainError::io(path, e))?;
    let mut ticks = Vec::new();
    let mut pending: Vec<PointCloud> = Vec::new();
    let mut ev = LogEvent::default();
    while reader
        .next_into(&mut ev)
        .map_err(|e| log_err(path, e.to_string()))?
    {
        match ev.channel.as_str() {
            c if c == channels::SENSOR_POINTS => match PointCloud::decode(&ev.data) {
                Ok(pc) => pending.push(pc),
                Err(_) => summary.undecodable += 1,
            },
            c if c == channels::EGO_STATE => match EgoState::decode(&ev.data) {
                Ok(ego) => ticks.push(LogTick {
                    ego,
                    clouds: std::mem::take(&mut pending),
                    truth: None,
                }),
                Err(_) => summary.undecodable += 1,
            },
            c if c == channels::SIM_TRUTH => match SimTruth::decode(&ev.data) {
                Ok(t) => {
                    if let Some(last) = ticks.last_mut() {
                        if last.ego.utime == t.utime {
                            last.truth = Some(t);
                        }
                    }
                }
                Err(_) => summary.undecodable += 1,
            },
            _ => {}
        }
    }
    summary.ticks += ticks.len() as u64;
    Ok(ticks)
}

/// Sensor extrinsics by id.
#[derive(Debug, Clone)]
pub struct Rig {
    by_id: HashMap<String, (SensorKind, gvf_core::Extrinsics)>,
}

impl Rig {
    /// From the simulator's sensor specs (the default rig plus the roof LIDAR covers every id the
    /// simulator writes; a deployment passes its own).
    pub fn from_specs(specs: &[SensorSpec]) -> Self {
        Rig {
            by_id: specs
                .iter()
                .map(|s| (s.id.clone(), (s.kind(), s.extrinsics)))
                .collect(),
        }
    }

    /// From `(sensor_id, kind, vehicle_from_sensor)` entries, e.g. a daemon config's
    /// `[[sensors]]` (a real vehicle's rig).
    pub fn new(
        entries: impl IntoIterator<Item = (String, SensorKind, gvf_core::Extrinsics)>,
    ) -> Self {
        Rig {
            by_id: entries
                .into_iter()
                .map(|(id, kind, e)| (id, (kind, e)))
                .collect(),
        }
    }

    /// The simulator's default radars and its roof LIDAR.
    pub fn simulator_default() -> Self {
        let mut specs = gvf_sim::sensors::default_rig();
        specs.push(gvf_sim::sensors::lidar_roof(32, 512));
        Self::from_specs(&specs)
    }
}

fn observe_tick(
    obs: &mut Observer,
    rig: &Rig,
    tick: &LogTick,
    current_action: f32,
    summary: &mut LogSummary,
) -> Result<()> {
    let mut isos = Vec::with_capacity(tick.clouds.len());
    let mut kinds = Vec::with_capacity(tick.clouds.len());
    for pc in &tick.clouds {
        match rig.by_id.get(&pc.sensor_id) {
            Some((kind, ext)) => {
                isos.push(Some(ext.vehicle_from_sensor()));
                kinds.push(*kind);
            }
            None => {
                summary.unknown_sensor_clouds += 1;
                isos.push(None);
                kinds.push(SensorKind::Radar);
            }
        }
    }
    let mut views = Vec::with_capacity(tick.clouds.len());
    for ((pc, iso), kind) in tick.clouds.iter().zip(&isos).zip(&kinds) {
        let Some(iso) = iso else { continue };
        let rv: &[f32] = if pc.radial_velocity.len() == pc.x.len() {
            &pc.radial_velocity
        } else {
            &[]
        };
        if let Ok(v) = CloudView::new(*kind, iso, &pc.x, &pc.y, &pc.z, rv) {
            views.push(v);
        }
    }
    let ego = EgoInput {
        speed_mps: tick.ego.speed_mps as f32,
        accel_mps2: tick.ego.accel_mps2 as f32,
    };
    obs.observe(tick.ego.utime, ego, &views, current_action)
}

/// Turn the ticks of one log into transitions for `cumulant` and push them into `buffer`.
pub fn push_transitions<P: ActionPolicies>(
    cumulant: Cumulant,
    rig: &Rig,
    perception: &PerceptionParams,
    ticks: &[LogTick],
    policies: &mut P,
    buffer: &mut ReplayBuffer,
    summary: &mut LogSummary,
) -> Result<()> {
    let mut obs = Observer::new(cumulant, *perception);
    let dim = obs.dim();
    if buffer.dim() != dim {
        return Err(TrainError::Shape(format!(
            "buffer of {} features for the {} GVF ({dim})",
            buffer.dim(),
            cumulant.as_str()
        )));
    }
    let (mut x, mut xn) = (vec![0.0f32; dim], vec![0.0f32; dim]);
    let mut fresh = true;
    let mut t = 0;
    while t + 1 < ticks.len() {
        let (cur, next) = (&ticks[t], &ticks[t + 1]);
        if fresh {
            obs.reset();
            let a0 = cur.ego.applied_target_speed_mps as f32;
            policies.reset(a0);
            observe_tick(&mut obs, rig, cur, a0, summary)?;
            summary.episodes += 1;
            fresh = false;
        }
        if next.ego.utime - cur.ego.utime > MAX_TICK_GAP_US || next.ego.utime <= cur.ego.utime {
            fresh = true;
            t += 1;
            continue;
        }
        let a = next.ego.applied_target_speed_mps as f32;
        obs.row(a, &mut x)?;
        obs.apply_action(a);
        observe_tick(&mut obs, rig, next, a, summary)?;
        let collision = next.truth.as_ref().map_or(0, |tr| tr.collision_kind);
        let mut c = obs.cumulant_value();
        if (cumulant == Cumulant::Front && collision == 1)
            || (cumulant == Cumulant::Rear && collision == 2)
        {
            c = 0.0;
        }
        let terminated = collision != 0;
        let a_next = policies.target(a);
        obs.row(a_next, &mut xn)?;
        buffer.push(&Transition {
            x: &x,
            action: a,
            cumulant: c,
            continuation: if terminated { 0.0 } else { 1.0 },
            x_next: &xn,
            action_next: a_next,
        })?;
        summary.transitions += 1;
        t += 1;
        if terminated {
            summary.terminations += 1;
            // Skip the rest of this log's ticks that belong to the crashed episode.
            while t + 1 < ticks.len()
                && ticks[t + 1].ego.utime - ticks[t].ego.utime <= MAX_TICK_GAP_US
            {
                t += 1;
            }
            fresh = true;
            t += 1;
        }
    }
    Ok(())
}

/// Read every log in `paths` into `buffer`.
pub fn load_logs<P: ActionPolicies>(
    cumulant: Cumulant,
    rig: &Rig,
    perception: &PerceptionParams,
    paths: &[impl AsRef<Path>],
    policies: &mut P,
    buffer: &mut ReplayBuffer,
) -> Result<LogSummary> {
    let mut summary = LogSummary::default();
    for p in paths {
        let ticks = read_ticks(p.as_ref(), &mut summary)?;
        push_transitions(
            cumulant,
            rig,
            perception,
            &ticks,
            policies,
            buffer,
            &mut summary,
        )?;
    }
    Ok(summary)
}
