//! [`Environment`] over `gvf_sim::World`: each episode is a fresh world of a scenario
//! (`random` for the safety GVFs, `random` without other vehicles for speed) with its own seed;
//! the commanded target speed is the action; the sensor clouds go through [`Observer`].
//! Collisions terminate (continuation 0, safety cumulant 0); the scenario's time limit does not.

use gvf_core::cumulant::Cumulant;
use gvf_core::{CloudView, EgoInput};
use gvf_sim::sensors::{SensorFrame, SensorSpec};
use gvf_sim::world::derive_seed;
use gvf_sim::{CollisionKind, EgoCommand, ScenarioSpec, Truth, World};

use crate::env::{Environment, EpisodeEnd, StepOutcome};
use crate::error::{Result, TrainError};
use crate::observe::{training_perception, Observer};

/// Seed stream of training episodes.
pub const TRAIN_STREAM: u64 = 0x7261_696e;
/// Seed stream of held-out evaluation episodes (never used for training).
pub const EVAL_STREAM: u64 = 0x6576_616c;
/// Seed stream of the validation episodes scored during training.
pub const VALIDATION_STREAM: u64 = 0x7661_6c69;

/// The world seed of episode `episode` of `stream` under the run seed `seed`.
pub fn episode_seed(seed: u64, stream: u64, episode: u64) -> u64 {
    derive_seed(derive_seed(seed, stream), episode)
}

/// The scenario a cumulant is trained on: `random` (with other vehicles) for front and rear,
/// `random` with `no_traffic=1` for speed.
pub fn training_scenario(cumulant: Cumulant) -> Result<ScenarioSpec> {
    let spec = ScenarioSpec::named("random").map_err(|e| TrainError::Upstream(e.to_string()))?;
    match cumulant {
        Cumulant::Speed => spec
            .with("no_traffic", "1")
            .map_err(|e| TrainError::Upstream(e.to_string())),
        _ => Ok(spec),
    }
}

/// The simulator as a GVF environment.
pub struct SimEnv {
    spec: ScenarioSpec,
    rig: Option<Vec<SensorSpec>>,
    seed: u64,
    stream: u64,
    world: Option<World>,
    frame: SensorFrame,
    observer: Observer,
    action: f32,
}

impl SimEnv {
    /// Episodes of `spec`; episode `k` uses world seed `episode_seed(seed, stream, k)`.
    /// `rig = None` is the simulator's default radar rig.
    pub fn new(
        cumulant: Cumulant,
        spec: ScenarioSpec,
        rig: Option<Vec<SensorSpec>>,
        seed: u64,
        stream: u64,
    ) -> Self {
        SimEnv {
            spec,
            rig,
            seed,
            stream,
            world: None,
            frame: SensorFrame::default(),
            observer: Observer::new(cumulant, training_perception()),
            action: 0.0,
        }
    }

    /// The current world (after `reset`).
    pub fn world(&self) -> Option<&World> {
        self.world.as_ref()
    }

    /// Ground truth now.
    pub fn truth(&self) -> Option<Truth> {
        self.world.as_ref().map(|w| w.truth())
    }

    /// The observer (perception and features of the current state).
    pub fn observer(&self) -> &Observer {
        &self.observer
    }

    fn world_mut(&mut self) -> Result<&mut World> {
        self.world
            .as_mut()
            .ok_or_else(|| TrainError::Config("step before reset".into()))
    }

    fn observe(&mut self) -> Result<()> {
        let world = self
            .world
            .as_mut()
            .ok_or_else(|| TrainError::Config("observe before reset".into()))?;
        world.sense(&mut self.frame);
        let ego = world.ego();
        let utime = gvf_sim::msgs::utime(world.time_us());
        let isos: Vec<_> = self
            .frame
            .clouds
            .iter()
            .map(|c| c.extrinsics.vehicle_from_sensor())
            .collect();
        let mut views = Vec::with_capacity(self.frame.clouds.len());
        for (c, iso) in self.frame.clouds.iter().zip(&isos) {
            let view = CloudView::new(
                c.kind,
                iso,
                &c.cloud.x,
                &c.cloud.y,
                &c.cloud.z,
                &c.cloud.radial_velocity,
            )
            .map_err(|e| TrainError::Upstream(format!("cloud {}: {e}", c.sensor_id)))?;
            views.push(view);
        }
        let ego_in = EgoInput {
            speed_mps: ego.speed_mps as f32,
            accel_mps2: ego.accel_mps2 as f32,
        };
        self.observer.observe(utime, ego_in, &views, self.action)
    }
}

impl Environment for SimEnv {
    fn feature_dim(&self) -> usize {
        self.observer.dim()
    }

    fn reset(&mut self, episode: u64) -> Result<f32> {
        let seed = episode_seed(self.seed, self.stream, episode);
        let world = match &self.rig {
            Some(rig) => World::with_rig(&self.spec, seed, rig.clone()),
            None => World::new(&self.spec, seed),
        };
        self.action = match world.last_command() {
            EgoCommand::TargetSpeed(v) => v as f32,
            EgoCommand::ThrottleBrake { .. } => world.ego().speed_mps as f32,
        };
        self.world = Some(world);
        self.observer.reset();
        self.observe()?;
        Ok(self.action)
    }

    fn features(&mut self, action: f32, out: &mut [f32]) -> Result<()> {
        self.observer.row(action, out)
    }

    fn step(&mut self, action: f32) -> Result<StepOutcome> {
        let r = self
            .world_mut()?
            .step(EgoCommand::TargetSpeed(action as f64));
        self.action = action;
        self.observer.apply_action(action);
        self.observe()?;
        let mut cumulant = self.observer.cumulant_value();
        let hit = matches!(
            (self.observer.cumulant(), r.collision),
            (Cumulant::Front, Some(CollisionKind::Front))
                | (Cumulant::Rear, Some(CollisionKind::Rear))
        );
        if hit {
            cumulant = 0.0;
        }
        let (continuation, end) = if r.collision.is_some() {
            (0.0, Some(EpisodeEnd::Terminated))
        } else if r.done {
            (1.0, Some(EpisodeEnd::TimeLimit))
        } else {
            (1.0, None)
        };
        Ok(StepOutcome {
            cumulant,
            continuation,
            end,
        })
    }
}
