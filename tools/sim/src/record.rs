//! Open-loop recording: run a scenario with a built-in driver and write every step's sensor
//! clouds, ego state and ground truth to an LCM event log (channels SENSOR_POINTS, EGO_STATE,
//! SIM_TRUTH). Event utimes come from `msgs::EPOCH_BASE_US`, so the bytes depend only on
//! (scenario, seed, options).

use crate::drivers::{Driver, DriverKind, EgoDriver};
use crate::error::SimError;
use crate::msgs::{ego_state_msg, fill_point_cloud, sim_truth_msg, utime};
use crate::scenario::ScenarioSpec;
use crate::sensors::{default_rig, default_rig_with_lidar, SensorFrame};
use crate::world::{CollisionKind, Truth, World};
use msg_types::channels;
use msg_types::log::LogWriter;
use msg_types::LcmMessage;
use std::io::Write;

/// What to record.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordOptions {
    /// Roof LIDAR resolution (beams, columns); `None` = radars only.
    pub lidar: Option<(usize, usize)>,
    /// The built-in driver that steers the ego.
    pub driver: DriverKind,
}

impl Default for RecordOptions {
    fn default() -> Self {
        RecordOptions {
            lidar: None,
            driver: DriverKind::Idm,
        }
    }
}

/// What a recording produced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RecordSummary {
    /// 20 Hz steps simulated (the recorded states are one more: the initial one).
    pub steps: u64,
    /// Log events written (sensor clouds, ego states and truths).
    pub events: u64,
    /// Sensor points written, over all clouds.
    pub points: u64,
    /// Encoded message bytes written (event payloads, without the log's framing).
    pub bytes: u64,
    /// Simulation time at the end of the recording (s).
    pub sim_time_s: f64,
    /// The ego's collision, if the episode ended in one.
    pub collision: Option<CollisionKind>,
}

/// Run `spec` with `seed` to its end and write the log; `on_step` sees the truth of every
/// recorded step (for plots and progress).
pub fn record_log<W: Write>(
    spec: &ScenarioSpec,
    seed: u64,
    opts: &RecordOptions,
    log: &mut LogWriter<W>,
    mut on_step: impl FnMut(&Truth, &World),
) -> Result<RecordSummary, SimError> {
    let rig = match opts.lidar {
        Some((beams, cols)) => default_rig_with_lidar(beams, cols),
        None => default_rig(),
    };
    let mut world = World::with_rig(spec, seed, rig);
    let mut driver = Driver::new(opts.driver, &world)?;
    let mut frame = SensorFrame::default();
    let mut pc = msg_types::PointCloud::default();
    let mut buf = Vec::new();
    let mut s = RecordSummary {
        steps: 0,
        events: 0,
        points: 0,
        bytes: 0,
        sim_time_s: 0.0,
        collision: None,
    };
    loop {
        let t_us = world.time_us();
        world.sense(&mut frame);
        for cloud in &frame.clouds {
            fill_point_cloud(cloud, t_us, &mut pc);
            buf.clear();
            pc.encode_into(&mut buf);
            log.write_event(utime(t_us), channels::SENSOR_POINTS, &buf)?;
            s.points += cloud.cloud.len() as u64;
            s.bytes += buf.len() as u64;
            s.events += 1;
        }
        let truth = world.truth();
        for (channel, data) in [
            (
                channels::EGO_STATE,
                ego_state_msg(&world.ego(), t_us).encode(),
            ),
            (channels::SIM_TRUTH, sim_truth_msg(&truth).encode()),
        ] {
            log.write_event(utime(t_us), channel, &data)?;
            s.bytes += data.len() as u64;
            s.events += 1;
        }
        on_step(&truth, &world);
        if world.is_done() {
            break;
        }
        let cmd = driver.command(&world);
        world.step(cmd);
        s.steps += 1;
    }
    log.flush()?;
    s.sim_time_s = world.time_us() as f64 * 1e-6;
    s.collision = world.truth().collision;
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use msg_types::log::LogReader;

    fn bytes(scenario: &str, seed: u64, opts: &RecordOptions) -> Vec<u8> {
        let spec = ScenarioSpec::named(scenario)
            .unwrap()
            .with("duration_s", "5")
            .unwrap();
        let mut log = LogWriter::new(Vec::new());
        record_log(&spec, seed, opts, &mut log, |_, _| {}).unwrap();
        log.into_inner().unwrap()
    }

    #[test]
    fn same_scenario_and_seed_give_byte_identical_logs() {
        let opts = RecordOptions {
            lidar: Some((4, 64)),
            driver: DriverKind::Behaviour,
        };
        let a = bytes("random", 3, &opts);
        assert_eq!(a, bytes("random", 3, &opts));
        assert_ne!(a, bytes("random", 4, &opts));
    }

    #[test]
    fn log_holds_every_channel_for_every_step() {
        let data = bytes("follow-and-stop", 1, &RecordOptions::default());
        let mut r = LogReader::new(&data[..]);
        let mut ev = msg_types::log::LogEvent::default();
        let mut counts = std::collections::BTreeMap::new();
        let mut last_truth = None;
        while r.next_into(&mut ev).unwrap() {
            *counts.entry(ev.channel.clone()).or_insert(0) += 1;
            if ev.channel == channels::SIM_TRUTH {
                last_truth = Some(ev.decode::<msg_types::SimTruth>().unwrap());
            }
        }
        // 5 s at 20 Hz plus the initial state: 101 steps, two radars each.
        assert_eq!(counts[channels::EGO_STATE], 101);
        assert_eq!(counts[channels::SIM_TRUTH], 101);
        assert_eq!(counts[channels::SENSOR_POINTS], 202);
        assert_eq!(last_truth.unwrap().utime, utime(5_000_000));
    }
}
