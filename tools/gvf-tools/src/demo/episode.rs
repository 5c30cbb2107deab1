//! One closed-loop episode: the daemon's tick loop against `gvf_sim` in-process (no network),
//! for the demo and `gvf-tools quality`. The simulator is the loop's input source: each 20 Hz
//! tick its clouds and ego state are encoded and decoded by the daemon's input path, the
//! pipeline ticks at the simulation time, and the ACC command drives the simulated ego; the
//! [`EpisodeSummary`] is collected on the way.

use std::sync::Arc;
use std::time::Instant;

use gvf_safetyd::config::Config;
use gvf_safetyd::error::DaemonError;
use gvf_safetyd::input::{InputCounters, InputDecoder};
use gvf_safetyd::output::{OutputSink, Telemetry};
use gvf_safetyd::run::{InputSource, MockClock, StopSignal, TickLoop};
use gvf_safetyd::stages::{Models, Pipeline, TickOutputs};
use gvf_sim::msgs::{ego_state_msg, fill_point_cloud, utime};
use gvf_sim::sensors::SensorFrame;
use gvf_sim::{EgoCommand, ScenarioSpec, World};
use msg_types::{AccCommand, LcmMessage, PointCloud, RearAlert as RearAlertMsg};

use super::summary::EpisodeSummary;

/// Called after each tick with the world (before it steps) and the tick's outputs.
pub type OnTick<'a> = &'a mut dyn FnMut(&World, &TickOutputs);

/// The simulator as the tick loop's input: senses at the tick time, steps after the tick.
struct SimSource<'a> {
    on_tick: OnTick<'a>,
    config: &'a Config,
    world: World,
    decoder: InputDecoder,
    frame: SensorFrame,
    cloud_msg: PointCloud,
    buf: Vec<u8>,
    /// When this tick's inputs were made (for the input-to-output latency).
    sensed_at: Instant,
    summary: EpisodeSummary,
}

impl InputSource for SimSource<'_> {
    fn feed(&mut self, now_us: i64, pipeline: &mut Pipeline) -> Result<(), DaemonError> {
        let t_us = self.world.time_us();
        debug_assert_eq!(
            utime(t_us),
            now_us,
            "the tick grid is the simulator's step grid"
        );
        self.sensed_at = Instant::now();
        self.world.sense(&mut self.frame);
        let bus = &self.config.bus;
        for cloud in &self.frame.clouds {
            fill_point_cloud(cloud, t_us, &mut self.cloud_msg);
            self.buf.clear();
            self.cloud_msg.encode_into(&mut self.buf);
            if let Some(m) = self
                .decoder
                .decode(&bus.sensor_points_channel, &self.buf, now_us)
            {
                pipeline.push_input(m);
            }
        }
        let ego = ego_state_msg(&self.world.ego(), t_us).encode();
        if let Some(m) = self.decoder.decode(&bus.ego_state_channel, &ego, now_us) {
            pipeline.push_input(m);
        }
        Ok(())
    }

    fn after_tick(
        &mut self,
        _now_us: i64,
        out: &TickOutputs,
        telemetry: &mut Telemetry,
    ) -> Result<bool, DaemonError> {
        telemetry.record_latency(self.sensed_at.elapsed().as_micros() as i64);
        (self.on_tick)(&self.world, out);
        let s = &mut self.summary;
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
        let truth = self.world.truth();
        if let Some(lead) = truth.lead {
            s.min_gap_m = Some(s.min_gap_m.map_or(lead.gap_m, |g: f64| g.min(lead.gap_m)));
            s.final_gap_m = Some(lead.gap_m);
        }
        s.max_decel_mps2 = s.max_decel_mps2.max(-truth.ego_accel_mps2);
        s.final_speed_mps = truth.ego_speed_mps;
        if let Some(c) = truth.collision {
            s.collision = Some(format!("{c:?}").to_lowercase());
        }
        if self.world.is_done() {
            return Ok(false);
        }
        self.world
            .step(EgoCommand::TargetSpeed(out.acc.target_speed_mps));
        s.steps += 1;
        Ok(true)
    }
}

/// The demo reads the pipeline's outputs directly; what it publishes goes nowhere.
struct Discard;

impl OutputSink for Discard {
    fn publish(&mut self, _utime_us: i64, _channel: &str, _data: &[u8]) -> std::io::Result<()> {
        Ok(())
    }
}

/// Run one scenario closed loop. Returns the summary and the models (to reuse).
pub fn run_episode(
    config: &Config,
    models: Models,
    scenario: &str,
    seed: u64,
    telemetry: &mut Telemetry,
) -> Result<(EpisodeSummary, Models), DaemonError> {
    let spec = ScenarioSpec::named(scenario).map_err(|e| DaemonError::Runtime(e.to_string()))?;
    run_world(
        config,
        models,
        World::new(&spec, seed),
        (scenario, seed),
        telemetry,
        &mut Discard,
        &mut |_, _| {},
    )
}

/// Run `world` closed loop (`label`: its scenario name and seed, for the summary), publishing
/// into `sink` and calling `on_tick` after each tick. Returns the summary and the models.
pub fn run_world(
    config: &Config,
    models: Models,
    world: World,
    (scenario, seed): (&str, u64),
    telemetry: &mut Telemetry,
    sink: &mut dyn OutputSink,
    on_tick: OnTick<'_>,
) -> Result<(EpisodeSummary, Models), DaemonError> {
    let start_us = utime(world.time_us());
    let decoder = InputDecoder::new(config, Arc::new(InputCounters::default()));
    let mut pipeline = Pipeline::new(config, models)?;
    pipeline.recycle_clouds_to(decoder.cloud_recycler());
    let mut source = SimSource {
        on_tick,
        config,
        world,
        decoder,
        frame: SensorFrame::default(),
        cloud_msg: PointCloud::default(),
        buf: Vec::new(),
        sensed_at: Instant::now(),
        summary: EpisodeSummary {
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
        },
    };
    let clock = MockClock::new(start_us);
    TickLoop {
        config,
        pipeline: &mut pipeline,
        clock: &clock,
        stop: &StopSignal::new(),
        real_time: None,
        events: None,
    }
    .run(start_us, 0, &mut source, sink, telemetry)?;
    Ok((source.summary, pipeline.into_models()))
}
