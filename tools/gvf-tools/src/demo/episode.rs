//! One demo episode: the daemon's pipeline closed loop against `gvf_sim` in-process (no
//! network). Each 20 Hz step the simulator's clouds and ego state are encoded, decoded by the
//! daemon's input path, ticked through the pipeline at the simulation time, and the ACC command
//! drives the simulated ego; the episode's [`EpisodeSummary`] is collected on the way.

use std::time::Instant;

use gvf_safetyd::config::Config;
use gvf_safetyd::error::DaemonError;
use gvf_safetyd::input::{InputCounters, InputDecoder};
use gvf_safetyd::pipeline::{Models, Pipeline, TickContext};
use gvf_safetyd::sink::VecSink;
use gvf_safetyd::telemetry::Telemetry;
use gvf_sim::msgs::{ego_state_msg, fill_point_cloud, utime};
use gvf_sim::sensors::SensorFrame;
use gvf_sim::{EgoCommand, ScenarioSpec, World};
use msg_types::{AccCommand, LcmMessage, PointCloud, RearAlert as RearAlertMsg};

use super::summary::EpisodeSummary;

/// Run one scenario closed loop. Returns the summary and the models (to reuse).
pub fn run_episode(
    config: &Config,
    models: Models,
    scenario: &str,
    seed: u64,
    telemetry: &mut Telemetry,
) -> Result<(EpisodeSummary, Models), DaemonError> {
    let spec = ScenarioSpec::named(scenario).map_err(|e| DaemonError::Runtime(e.to_string()))?;
    let mut world = World::new(&spec, seed);
    let decoder = InputDecoder::new(config, std::sync::Arc::new(InputCounters::default()));
    let mut pipeline = Pipeline::new(config, models)?;
    pipeline.recycle_clouds_to(decoder.cloud_recycler());
    let mut sink = VecSink::default();
    let mut frame = SensorFrame::default();
    let mut pc = PointCloud::default();
    let mut buf = Vec::new();
    let mut s = EpisodeSummary {
        scenario: scenario.into(),
        seed,
        steps: 0,
        min_gap_m: None,
        final_gap_m: None,
        final_speed_mps: 0.0,
        max_decel_mps2: 0.0,
        caution_ticks: 0,
        danger_ticks: 0,
        fail_safe_ticks: 0,
        decelerate_ticks: 0,
        collision: None,
    };
    let period_us = config.period_us();
    let mut tick = 0;
    loop {
        let t_us = world.time_us();
        let now_us = utime(t_us);
        let t_in = Instant::now();
        world.sense(&mut frame);
        for cloud in &frame.clouds {
            fill_point_cloud(cloud, t_us, &mut pc);
            buf.clear();
            pc.encode_into(&mut buf);
            if let Some(m) = decoder.decode(&config.bus.sensor_points_channel, &buf, now_us) {
                pipeline.push_input(m);
            }
        }
        let ego = ego_state_msg(&world.ego(), t_us).encode();
        if let Some(m) = decoder.decode(&config.bus.ego_state_channel, &ego, now_us) {
            pipeline.push_input(m);
        }
        let ctx = TickContext { tick, now_us };
        let t_tick = Instant::now();
        sink.messages.clear();
        pipeline.tick(&ctx, &mut sink, None, telemetry);
        telemetry.record_tick_compute(t_tick.elapsed().as_micros() as i64);
        telemetry.record_latency(t_in.elapsed().as_micros() as i64);
        let out = pipeline.outputs();
        match out.alert.level {
            RearAlertMsg::LEVEL_CAUTION => s.caution_ticks += 1,
            RearAlertMsg::LEVEL_DANGER => s.danger_ticks += 1,
            _ => {}
        }
        match out.acc.mode {
            AccCommand::MODE_FAIL_SAFE => s.fail_safe_ticks += 1,
            AccCommand::MODE_SAFETY_DECELERATE => s.decelerate_ticks += 1,
            _ => {}
        }
        let truth = world.truth();
        if let Some(lead) = truth.lead {
            s.min_gap_m = Some(s.min_gap_m.map_or(lead.gap_m, |g: f64| g.min(lead.gap_m)));
            s.final_gap_m = Some(lead.gap_m);
        }
        s.max_decel_mps2 = s.max_decel_mps2.max(-truth.ego_accel_mps2);
        s.final_speed_mps = truth.ego_speed_mps;
        if let Some(c) = truth.collision {
            s.collision = Some(format!("{c:?}").to_lowercase());
        }
        if world.is_done() {
            break;
        }
        world.step(EgoCommand::TargetSpeed(out.acc.target_speed_mps));
        s.steps += 1;
        tick += 1;
        debug_assert_eq!(utime(world.time_us()) - now_us, period_us);
    }
    Ok((s, pipeline.into_models()))
}
