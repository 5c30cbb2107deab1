//! The simulated world: ego plus other vehicles in lanes, stepped at 20 Hz with 100 Hz physics
//! sub-steps, collision detection, ground truth, and sensing through the configured rig.
//! Deterministic from (scenario, seed).

use crate::delay::Perception;
use crate::ego::{EgoCommand, EgoParams, EgoVehicle};
use crate::geometry::{car, front_x_m, rear_x_m, VehicleGeometry, EGO_GEOMETRY};
use crate::scenario::{ScenarioKind, ScenarioParams, ScenarioSpec};
use crate::sensors::rig::{default_rig, SensorModelSpec, SensorSpec, RADAR_FRONT_ID};
use crate::sensors::scene::{Scene, SceneBox};
use crate::sensors::{Cloud, LidarModel, RadarModel, SensorCloud, SensorFrame};
use crate::traffic::{DriverType, RandomEvents, ScheduledEvent, Vehicle, VehicleEvent};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

/// Output step (20 Hz).
pub const STEP_US: i64 = 50_000;
/// Output step in seconds (the same 50 ms as [`STEP_US`]).
pub(crate) const STEP_S: f64 = 0.05;
/// Physics sub-steps per output step (100 Hz).
pub const SUBSTEPS: i64 = 5;
/// Physics sub-step in seconds (10 ms).
const SUBSTEP_S: f64 = STEP_S / SUBSTEPS as f64;
/// Physics sub-step in microseconds (10 ms).
const SUBSTEP_US: i64 = STEP_US / SUBSTEPS;
/// Lateral distance between lane centres; lane 0 is the ego lane, lane 1 is to its left.
pub const LANE_WIDTH_M: f64 = 3.5;

/// Which end of the ego was hit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CollisionKind {
    /// The ego's front bumper reached the rear bumper of the vehicle ahead in its lane.
    Front,
    /// The front bumper of the vehicle behind in the ego lane reached the ego's rear bumper.
    Rear,
}

impl CollisionKind {
    /// `sim_truth_t.collision_kind` code: 1 front, 2 rear.
    pub fn code(self) -> i8 {
        match self {
            CollisionKind::Front => 1,
            CollisionKind::Rear => 2,
        }
    }
}

/// Outcome of one 20 Hz step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StepResult {
    /// The ego's collision, if one has happened in this or an earlier step (it ends the episode).
    pub collision: Option<CollisionKind>,
    /// Collision or the scenario's duration reached; further steps do nothing.
    pub done: bool,
}

/// The ego's state as its own speed-control layer reports it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EgoState {
    /// Rear-axle position along the lane (m), 0 at the start of the episode.
    pub position_m: f64,
    /// Longitudinal speed (m/s, never negative).
    pub speed_mps: f64,
    /// Longitudinal acceleration (m/s², negative when braking).
    pub accel_mps2: f64,
    /// The target speed the speed controller tracks now (m/s); in throttle/brake mode, the
    /// current speed.
    pub applied_target_speed_mps: f64,
    /// Throttle pedal position in [0, 1] (commanded, or the equivalent under target-speed control).
    pub throttle: f64,
    /// Brake pedal position in [0, 1] (commanded, or the equivalent under target-speed control).
    pub brake: f64,
}

/// Ground truth about one other vehicle relative to the ego.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OtherTruth {
    /// The simulator's id of the vehicle (1-based, stable for the episode).
    pub vehicle_id: u32,
    /// Bumper to bumper (lead: its rear to ego front; rear: ego rear to its front).
    pub gap_m: f64,
    /// Its longitudinal speed over ground (m/s).
    pub speed_mps: f64,
    /// Its longitudinal acceleration (m/s²).
    pub accel_mps2: f64,
}

/// Ground truth of the world at the current time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Truth {
    /// Simulation time since the start of the episode (µs).
    pub time_us: i64,
    /// Ego rear-axle position along the lane (m).
    pub ego_position_m: f64,
    /// Ego longitudinal speed (m/s).
    pub ego_speed_mps: f64,
    /// Ego longitudinal acceleration (m/s²).
    pub ego_accel_mps2: f64,
    /// The nearest vehicle ahead in the ego lane, if any.
    pub lead: Option<OtherTruth>,
    /// The nearest vehicle behind in the ego lane, if any.
    pub rear: Option<OtherTruth>,
    /// The ego's collision, if one has happened.
    pub collision: Option<CollisionKind>,
}

/// Independent random streams derived from the episode seed (splitmix64).
pub fn derive_seed(seed: u64, stream: u64) -> u64 {
    let mut z = seed ^ stream.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

const STREAM_SCENARIO: u64 = 1;
const STREAM_TRAFFIC: u64 = 2;
const STREAM_SENSOR_BASE: u64 = 100;

enum SensorModel {
    Radar(Box<RadarModel>),
    Lidar(Box<LidarModel>),
}

struct MountedSensor {
    spec: SensorSpec,
    model: SensorModel,
}

/// The shifts of the ego and its sensors still to come (`shift_start_s` > 0).
#[derive(Debug, Clone, Copy)]
struct PendingShift {
    at_us: i64,
    /// The ego's lag from then.
    lag_tau_s: f64,
}

/// The world. Build with `World::new` (radar-only default rig) or `World::with_rig`.
pub struct World {
    scenario: ScenarioKind,
    base: ScenarioKind,
    params: ScenarioParams,
    seed: u64,
    ego: EgoVehicle,
    ego_geometry: VehicleGeometry,
    vehicles: Vec<Vehicle>,
    rng: StdRng,
    sensors: Vec<MountedSensor>,
    scene: Scene,
    time_us: i64,
    duration_us: i64,
    collision: Option<CollisionKind>,
    last_command: EgoCommand,
    pending_shift: Option<PendingShift>,
}

fn random_geometry(rng: &mut StdRng) -> VehicleGeometry {
    let length_m = rng.random_range(4.2..5.2);
    let width_m = rng.random_range(1.75..1.95);
    car(length_m, width_m, rng.random_range(1.4..1.7))
}

/// The front radar where the scenario's `front_sensor_raise_m` and `front_sensor_pitch_down_deg`
/// put it (a sensor moved without telling the daemon); every other sensor as given.
fn mount_shifted(mut spec: SensorSpec, params: &ScenarioParams) -> SensorSpec {
    if spec.id == RADAR_FRONT_ID {
        spec.extrinsics.z_m += params.front_sensor_raise_m as f32;
        // Positive pitch about y turns the x axis towards −z: nose down.
        spec.extrinsics.pitch_rad += params.front_sensor_pitch_down_deg.to_radians() as f32;
    }
    spec
}

impl World {
    /// A world with the default radar rig (`sensors::default_rig()`).
    pub fn new(spec: &ScenarioSpec, seed: u64) -> World {
        World::with_rig(spec, seed, default_rig())
    }

    /// A world with an explicit sensor rig (e.g. `default_rig_with_lidar(128, 1024)`, or none).
    pub fn with_rig(spec: &ScenarioSpec, seed: u64, rig: Vec<SensorSpec>) -> World {
        let mut scen_rng = StdRng::seed_from_u64(derive_seed(seed, STREAM_SCENARIO));
        let (base, params) = spec.resolve(&mut scen_rng);
        let shift_at_us = (params.shift_start_s * 1e6).round() as i64;
        let pending_shift = (shift_at_us > 0).then_some(PendingShift {
            at_us: shift_at_us,
            lag_tau_s: params.ego_lag_tau_s,
        });
        let ego_params = EgoParams {
            lag_tau_s: if pending_shift.is_some() {
                ScenarioParams::defaults(base).ego_lag_tau_s
            } else {
                params.ego_lag_tau_s
            },
            max_accel_mps2: params.ego_max_accel_mps2,
            max_decel_mps2: params.ego_max_decel_mps2,
            max_jerk_mps3: params.ego_max_jerk_mps3,
            ..EgoParams::default()
        };
        let ego_geometry = EGO_GEOMETRY;
        let ego = EgoVehicle::new(ego_params, 0.0, params.ego_speed_mps);
        let vehicles = build_traffic(&params, &ego, &ego_geometry, &mut scen_rng);
        let sensors = rig
            .into_iter()
            .map(|spec| {
                if pending_shift.is_some() {
                    spec
                } else {
                    mount_shifted(spec, &params)
                }
            })
            .enumerate()
            .map(|(i, spec)| {
                let s = derive_seed(seed, STREAM_SENSOR_BASE + i as u64);
                let model = match &spec.model {
                    SensorModelSpec::Radar(p) => {
                        SensorModel::Radar(Box::new(RadarModel::new(*p, &spec.extrinsics, s)))
                    }
                    SensorModelSpec::Lidar(p) => {
                        SensorModel::Lidar(Box::new(LidarModel::new(*p, &spec.extrinsics, s)))
                    }
                };
                MountedSensor { spec, model }
            })
            .collect();
        let mut world = World {
            scenario: spec.kind,
            base,
            duration_us: (params.duration_s * 1e6).round() as i64,
            params,
            seed,
            ego,
            ego_geometry,
            vehicles,
            rng: StdRng::seed_from_u64(derive_seed(seed, STREAM_TRAFFIC)),
            sensors,
            scene: Scene::default(),
            time_us: 0,
            collision: None,
            last_command: EgoCommand::TargetSpeed(0.0),
            pending_shift,
        };
        world.last_command = EgoCommand::TargetSpeed(
            world
                .params
                .ego_target_mps
                .min(world.ego.speed_mps.max(0.0)),
        );
        for i in 0..world.vehicles.len() {
            let p = world.perceive(i);
            world.vehicles[i].prime_perception(p);
        }
        world
    }

    /// Advance one 20 Hz step (5 physics sub-steps) under `cmd`.
    pub fn step(&mut self, cmd: EgoCommand) -> StepResult {
        if self.is_done() {
            return StepResult {
                collision: self.collision,
                done: true,
            };
        }
        self.last_command = cmd;
        self.apply_due_shift();
        for sub in 0..SUBSTEPS {
            let now_us = self.time_us + sub * SUBSTEP_US;
            for i in 0..self.vehicles.len() {
                let p = self.perceive(i);
                let rng = &mut self.rng;
                self.vehicles[i].decide(p, now_us, SUBSTEP_S, rng);
            }
            self.ego.advance(cmd, SUBSTEP_S);
            for v in &mut self.vehicles {
                v.integrate(SUBSTEP_S);
            }
            self.resolve_other_overlaps();
            if let Some(c) = self.detect_collision() {
                self.collision = Some(c);
                break;
            }
        }
        self.time_us += STEP_US;
        StepResult {
            collision: self.collision,
            done: self.is_done(),
        }
    }

    /// From `shift_start_s` on: the ego's lag and the front radar's mount the scenario shifts
    /// to (the radar keeps its noise stream).
    fn apply_due_shift(&mut self) {
        let Some(shift) = self.pending_shift else {
            return;
        };
        if self.time_us < shift.at_us {
            return;
        }
        self.pending_shift = None;
        self.ego.params.lag_tau_s = shift.lag_tau_s;
        for s in &mut self.sensors {
            let moved = mount_shifted(s.spec.clone(), &self.params);
            if moved.extrinsics != s.spec.extrinsics {
                if let SensorModel::Radar(r) = &mut s.model {
                    r.remount(&moved.extrinsics);
                }
                s.spec = moved;
            }
        }
    }

    /// Leader of vehicle `i` in its lane (ego included): gap and speed.
    fn perceive(&self, i: usize) -> Perception {
        let me = &self.vehicles[i];
        let mut best: Option<(f64, f64, f64)> = None; // (position, gap, speed)
        let mut consider = |pos: f64, rear_bumper: f64, speed: f64| {
            if pos > me.position_m && best.is_none_or(|(bp, _, _)| pos < bp) {
                best = Some((pos, rear_bumper - me.front_bumper_m(), speed));
            }
        };
        if me.lane == 0 {
            consider(
                self.ego.position_m,
                self.ego.position_m + rear_x_m(&self.ego_geometry),
                self.ego.speed_mps,
            );
        }
        for (j, v) in self.vehicles.iter().enumerate() {
            if j != i && v.lane == me.lane {
                consider(v.position_m, v.rear_bumper_m(), v.speed_mps);
            }
        }
        Perception {
            leader: best.map(|(_, gap, speed)| (gap, speed)),
        }
    }

    /// Other vehicles never pass through each other (their crashes are not the ego's episode end).
    fn resolve_other_overlaps(&mut self) {
        let n = self.vehicles.len();
        for i in 0..n {
            let mut leader: Option<usize> = None;
            for j in 0..n {
                if j != i
                    && self.vehicles[j].lane == self.vehicles[i].lane
                    && self.vehicles[j].position_m > self.vehicles[i].position_m
                    && leader
                        .is_none_or(|l| self.vehicles[j].position_m < self.vehicles[l].position_m)
                {
                    leader = Some(j);
                }
            }
            if let Some(l) = leader {
                // Only if the ego is not in between.
                let ego_between = self.vehicles[i].lane == 0
                    && self.ego.position_m > self.vehicles[i].position_m
                    && self.ego.position_m < self.vehicles[l].position_m;
                let overlap = self.vehicles[i].front_bumper_m() - self.vehicles[l].rear_bumper_m();
                if !ego_between && overlap > 0.0 {
                    let lead_speed = self.vehicles[l].speed_mps;
                    let v = &mut self.vehicles[i];
                    v.position_m -= overlap;
                    v.speed_mps = v.speed_mps.min(lead_speed);
                }
            }
        }
    }

    fn detect_collision(&self) -> Option<CollisionKind> {
        let front = self.ego.position_m + front_x_m(&self.ego_geometry);
        let rear = self.ego.position_m + rear_x_m(&self.ego_geometry);
        for v in self.vehicles.iter().filter(|v| v.lane == 0) {
            if v.position_m >= self.ego.position_m {
                if v.rear_bumper_m() <= front {
                    return Some(CollisionKind::Front);
                }
            } else if v.front_bumper_m() >= rear {
                return Some(CollisionKind::Rear);
            }
        }
        None
    }

    /// Whether the episode is over: the ego collided or the scenario's duration is reached.
    pub fn is_done(&self) -> bool {
        self.collision.is_some() || self.time_us >= self.duration_us
    }

    /// Simulation time since the start of the episode (µs).
    pub fn time_us(&self) -> i64 {
        self.time_us
    }

    /// The scenario's duration (µs); the episode ends at this time if there is no collision.
    pub fn duration_us(&self) -> i64 {
        self.duration_us
    }

    /// The scenario asked for (may be `Random`).
    pub fn scenario(&self) -> ScenarioKind {
        self.scenario
    }

    /// The concrete scenario this episode plays (never `Random`).
    pub fn base_scenario(&self) -> ScenarioKind {
        self.base
    }

    /// The resolved parameters this episode plays (defaults, randomisation and overrides applied).
    pub fn params(&self) -> &ScenarioParams {
        &self.params
    }

    /// The episode seed the world was built with.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// The ego car's body geometry (vehicle frame).
    pub fn ego_geometry(&self) -> &VehicleGeometry {
        &self.ego_geometry
    }

    /// The command of the last step; before the first, a target speed of the scenario's
    /// cruise target capped at the starting speed.
    pub fn last_command(&self) -> EgoCommand {
        self.last_command
    }

    /// Other vehicles (read-only).
    pub fn vehicles(&self) -> &[Vehicle] {
        &self.vehicles
    }

    /// The ego's current state from its speed-control layer.
    pub fn ego(&self) -> EgoState {
        EgoState {
            position_m: self.ego.position_m,
            speed_mps: self.ego.speed_mps,
            accel_mps2: self.ego.accel_mps2,
            applied_target_speed_mps: self.ego.applied_target_speed_mps,
            throttle: self.ego.throttle,
            brake: self.ego.brake,
        }
    }

    /// Ground truth now: the ego, the nearest vehicles ahead and behind in its lane, any collision.
    pub fn truth(&self) -> Truth {
        let front = self.ego.position_m + front_x_m(&self.ego_geometry);
        let rear = self.ego.position_m + rear_x_m(&self.ego_geometry);
        let mut lead: Option<(f64, OtherTruth)> = None;
        let mut behind: Option<(f64, OtherTruth)> = None;
        for v in self.vehicles.iter().filter(|v| v.lane == 0) {
            let t = |gap_m: f64| OtherTruth {
                vehicle_id: v.id,
                gap_m,
                speed_mps: v.speed_mps,
                accel_mps2: v.accel_mps2,
            };
            if v.position_m >= self.ego.position_m {
                if lead.is_none_or(|(p, _)| v.position_m < p) {
                    lead = Some((v.position_m, t(v.rear_bumper_m() - front)));
                }
            } else if behind.is_none_or(|(p, _)| v.position_m > p) {
                behind = Some((v.position_m, t(rear - v.front_bumper_m())));
            }
        }
        Truth {
            time_us: self.time_us,
            ego_position_m: self.ego.position_m,
            ego_speed_mps: self.ego.speed_mps,
            ego_accel_mps2: self.ego.accel_mps2,
            lead: lead.map(|(_, t)| t),
            rear: behind.map(|(_, t)| t),
            collision: self.collision,
        }
    }

    /// The configured sensors.
    pub fn rig(&self) -> Vec<SensorSpec> {
        self.sensors.iter().map(|s| s.spec.clone()).collect()
    }

    fn build_scene(&mut self) {
        self.scene.boxes.clear();
        self.scene.ego_speed_mps = self.ego.speed_mps as f32;
        let g = self.ego_geometry;
        self.scene.boxes.push(SceneBox {
            min: [g.rear_bumper_x_m, -0.5 * g.width_m, 0.0],
            max: [g.front_bumper_x_m, 0.5 * g.width_m, g.height_m],
            rel_velocity_x_mps: 0.0,
            is_ego: true,
        });
        for v in &self.vehicles {
            let y0 = v.lane as f64 * LANE_WIDTH_M;
            let x_rear = v.rear_bumper_m() - self.ego.position_m;
            self.scene.boxes.push(SceneBox {
                min: [x_rear as f32, y0 as f32 - 0.5 * v.geometry.width_m, 0.0],
                max: [
                    (x_rear + v.geometry.length_m as f64) as f32,
                    y0 as f32 + 0.5 * v.geometry.width_m,
                    v.geometry.height_m,
                ],
                rel_velocity_x_mps: (v.speed_mps - self.ego.speed_mps) as f32,
                is_ego: false,
            });
        }
    }

    /// Fill `frame` with one capture from every configured sensor, reusing its arrays.
    pub fn sense(&mut self, frame: &mut SensorFrame) {
        self.apply_due_shift();
        self.build_scene();
        frame.time_us = self.time_us;
        let same_layout = frame.clouds.len() == self.sensors.len()
            && frame
                .clouds
                .iter()
                .zip(&self.sensors)
                .all(|(c, s)| c.sensor_id == s.spec.id);
        if !same_layout {
            frame.clouds = self
                .sensors
                .iter()
                .map(|s| SensorCloud {
                    sensor_id: s.spec.id.clone(),
                    kind: s.spec.kind(),
                    extrinsics: s.spec.extrinsics,
                    cloud: Cloud::default(),
                })
                .collect();
        }
        for (s, out) in self.sensors.iter_mut().zip(frame.clouds.iter_mut()) {
            out.extrinsics = s.spec.extrinsics;
            match &mut s.model {
                SensorModel::Radar(r) => r.scan(&self.scene, &mut out.cloud),
                SensorModel::Lidar(l) => l.scan(&self.scene, &mut out.cloud),
            }
        }
    }
}

/// Place the lead (plus vehicles ahead of it) and the rear vehicle as the parameters say.
fn build_traffic(
    p: &ScenarioParams,
    ego: &EgoVehicle,
    eg: &VehicleGeometry,
    rng: &mut StdRng,
) -> Vec<Vehicle> {
    let mut out = Vec::new();
    if p.no_traffic {
        return out;
    }
    let rate = p.random_events_per_min / 60.0;
    let front_events = (rate > 0.0).then_some(RandomEvents {
        rate_per_s: rate,
        weights: [0.4, 0.3, 0.2, 0.1],
    });
    let mut next_id = 1u32;
    if p.lead_present {
        let mut schedule = Vec::new();
        if p.lead_brake_time_s >= 0.0 {
            let mut t = p.lead_brake_time_s;
            while t < p.duration_s {
                schedule.push(ScheduledEvent {
                    at_us: (t * 1e6).round() as i64,
                    event: VehicleEvent::HardBrakeToStop {
                        decel_mps2: p.lead_decel_mps2,
                        hold_s: p.lead_hold_s,
                    },
                });
                if p.stop_go_period_s <= 0.0 {
                    break;
                }
                t += p.stop_go_period_s;
            }
        }
        let mut rear_bumper = ego.position_m + front_x_m(eg) + p.lead_gap_m;
        let mut chain = Vec::new();
        for k in 0..=p.extra_ahead {
            let g = random_geometry(rng);
            let desired = if k == 0 {
                p.lead_speed_mps
            } else {
                p.lead_speed_mps * rng.random_range(0.95..1.15)
            };
            let (mut idm, delay) = DriverType::Attentive.sample(desired, rng);
            idm.max_decel_mps2 = idm.max_decel_mps2.max(p.lead_decel_mps2);
            let pos = rear_bumper - rear_x_m(&g);
            let mut v = Vehicle::new(
                next_id,
                0,
                g,
                pos,
                p.lead_speed_mps,
                DriverType::Attentive,
                idm,
                delay,
                SUBSTEP_S,
                if k == 0 {
                    std::mem::take(&mut schedule)
                } else {
                    Vec::new()
                },
                front_events,
            );
            if k == 0 && p.lead_parked {
                v.park();
            }
            next_id += 1;
            rear_bumper = v.front_bumper_m() + p.traffic_gap_m;
            chain.push(v);
        }
        out.extend(chain);
    }
    if p.rear_present {
        let g = random_geometry(rng);
        let (idm, delay) = p.rear_driver.sample(p.rear_desired_speed_mps, rng);
        let rear_events = match p.rear_driver {
            DriverType::Inattentive => Some(RandomEvents {
                rate_per_s: 6.0 / 60.0 + rate,
                weights: [0.0, 0.0, 0.0, 1.0],
            }),
            _ => (rate > 0.0).then_some(RandomEvents {
                rate_per_s: rate,
                weights: [0.0, 0.3, 0.4, 0.3],
            }),
        };
        let front_bumper = ego.position_m + rear_x_m(eg) - p.rear_gap_m;
        out.push(Vehicle::new(
            next_id,
            0,
            g,
            front_bumper - front_x_m(&g),
            p.rear_speed_mps,
            p.rear_driver,
            idm,
            delay,
            SUBSTEP_S,
            Vec::new(),
            rear_events,
        ));
    }
    out
}
