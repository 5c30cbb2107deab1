//! Other vehicles: IDM car-following drivers with per-driver random parameters, a reaction delay
//! on what they perceive, and scripted or random events (hard braking to a stop, slowdowns,
//! accelerations, attention lapses).

use crate::delay::{DelayBuffer, Perception};
use crate::geometry::{front_x_m, rear_x_m, VehicleGeometry};
use crate::idm::{idm_accel_mps2, IdmParams};
use rand::rngs::StdRng;
use rand::Rng;

/// Driver character; used for rear drivers (and sampled for the `random` scenario).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DriverType {
    /// Short reaction delay, comfortable headway.
    Attentive,
    /// Long reaction delay.
    Slow,
    /// Short headway and small minimum gap.
    Tailgating,
    /// Normal parameters but with random attention lapses (perception frozen).
    Inattentive,
}

impl DriverType {
    /// The driver type with this name (`attentive`, `slow`, `tailgating`, `inattentive`).
    pub fn parse(s: &str) -> Option<DriverType> {
        match s {
            "attentive" => Some(DriverType::Attentive),
            "slow" => Some(DriverType::Slow),
            "tailgating" => Some(DriverType::Tailgating),
            "inattentive" => Some(DriverType::Inattentive),
            _ => None,
        }
    }

    /// The name `parse` accepts for this driver type.
    pub fn name(self) -> &'static str {
        match self {
            DriverType::Attentive => "attentive",
            DriverType::Slow => "slow",
            DriverType::Tailgating => "tailgating",
            DriverType::Inattentive => "inattentive",
        }
    }

    /// Sample IDM parameters and a reaction delay (s) for this driver type.
    pub fn sample(self, desired_speed_mps: f64, rng: &mut StdRng) -> (IdmParams, f64) {
        let mut p = IdmParams {
            desired_speed_mps,
            time_headway_s: rng.random_range(1.2..1.8),
            min_gap_m: rng.random_range(1.5..3.0),
            max_accel_mps2: rng.random_range(1.2..2.0),
            comfort_decel_mps2: rng.random_range(2.0..3.0),
            max_decel_mps2: rng.random_range(7.0..9.0),
            delta: 4.0,
        };
        let delay_s = match self {
            DriverType::Attentive => rng.random_range(0.3..0.8),
            DriverType::Slow => rng.random_range(1.2..2.0),
            DriverType::Tailgating => {
                p.time_headway_s = rng.random_range(0.4..0.7);
                p.min_gap_m = rng.random_range(0.8..1.5);
                rng.random_range(0.6..1.0)
            }
            DriverType::Inattentive => rng.random_range(0.5..1.0),
        };
        (p, delay_s)
    }
}

/// An event that changes a driver's behaviour for a while.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum VehicleEvent {
    /// Brake at this deceleration to a stop, stand `hold_s`, then resume car-following.
    HardBrakeToStop {
        /// Braking deceleration (m/s², positive).
        decel_mps2: f64,
        /// How long the vehicle stands after it has stopped (s).
        hold_s: f64,
    },
    /// Change the desired speed to `speed_mps` for `duration_s` (a slowdown or an acceleration).
    DesiredSpeed {
        /// The temporary IDM desired speed (m/s).
        speed_mps: f64,
        /// How long the desired speed stays changed (s).
        duration_s: f64,
    },
    /// Perception frozen for `duration_s` (the driver looks away).
    AttentionLapse {
        /// How long the driver's perception stays frozen (s).
        duration_s: f64,
    },
}

/// A time-stamped event for one vehicle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScheduledEvent {
    /// Simulation time at which the event starts (µs since the start of the episode).
    pub at_us: i64,
    /// The event.
    pub event: VehicleEvent,
}

/// Random event generation for one vehicle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RandomEvents {
    /// Poisson rate of any event.
    pub rate_per_s: f64,
    /// Relative weights of hard-brake, slowdown, acceleration, attention lapse.
    pub weights: [f64; 4],
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Mode {
    Follow,
    Braking {
        decel_mps2: f64,
        hold_s: f64,
    },
    Holding {
        until_us: i64,
    },
    /// Never moves (a broken-down or queued vehicle).
    Parked,
}

/// One non-ego vehicle. `position_m` is its rear-axle position along its lane.
#[derive(Debug, Clone)]
pub struct Vehicle {
    /// The simulator's id of the vehicle (1-based, stable for the episode).
    pub id: u32,
    /// Lane index: 0 is the ego lane, 1 the lane to its left.
    pub lane: u8,
    /// Body geometry in the vehicle's own frame (origin below the rear axle).
    pub geometry: VehicleGeometry,
    /// Rear-axle position along its lane (m), in the same coordinate as the ego's position.
    pub position_m: f64,
    /// Longitudinal speed (m/s, never negative).
    pub speed_mps: f64,
    /// Longitudinal acceleration of the last sub-step (m/s²).
    pub accel_mps2: f64,
    /// The driver character its parameters were sampled for.
    pub driver_type: DriverType,
    /// The driver's current IDM parameters (events change the desired speed for a while).
    pub idm: IdmParams,
    /// How long ago the perception it acts on was taken (s).
    pub reaction_delay_s: f64,
    base_desired_speed_mps: f64,
    desired_until_us: Option<i64>,
    lapse_until_us: Option<i64>,
    last_attended: Perception,
    mode: Mode,
    perception: DelayBuffer,
    schedule: Vec<ScheduledEvent>,
    next_event: usize,
    random_events: Option<RandomEvents>,
}

impl Vehicle {
    /// A car-following vehicle. `schedule` is sorted here.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        id: u32,
        lane: u8,
        geometry: VehicleGeometry,
        position_m: f64,
        speed_mps: f64,
        driver_type: DriverType,
        idm: IdmParams,
        reaction_delay_s: f64,
        substep_s: f64,
        mut schedule: Vec<ScheduledEvent>,
        random_events: Option<RandomEvents>,
    ) -> Self {
        schedule.sort_by_key(|e| e.at_us);
        let steps = (reaction_delay_s / substep_s).round().max(0.0) as usize;
        let initial = Perception { leader: None };
        Vehicle {
            id,
            lane,
            geometry,
            position_m,
            speed_mps,
            accel_mps2: 0.0,
            driver_type,
            idm,
            reaction_delay_s,
            base_desired_speed_mps: idm.desired_speed_mps,
            desired_until_us: None,
            lapse_until_us: None,
            last_attended: initial,
            mode: Mode::Follow,
            perception: DelayBuffer::new(steps, initial),
            schedule,
            next_event: 0,
            random_events,
        }
    }

    /// Make this vehicle stand still for the whole episode.
    pub fn park(&mut self) {
        self.mode = Mode::Parked;
        self.speed_mps = 0.0;
    }

    /// Pre-fill the delay line with the perception at the start (so the driver begins settled).
    pub fn prime_perception(&mut self, now: Perception) {
        self.perception = DelayBuffer::new(self.perception.delay_steps(), now);
        self.last_attended = now;
    }

    /// Front bumper position along its lane (m).
    pub(crate) fn front_bumper_m(&self) -> f64 {
        self.position_m + front_x_m(&self.geometry)
    }

    /// Rear bumper position along its lane (m).
    pub(crate) fn rear_bumper_m(&self) -> f64 {
        self.position_m + rear_x_m(&self.geometry)
    }

    fn start_event(&mut self, ev: VehicleEvent, now_us: i64) {
        match ev {
            VehicleEvent::HardBrakeToStop { decel_mps2, hold_s } => {
                if self.mode != Mode::Parked {
                    self.mode = Mode::Braking { decel_mps2, hold_s };
                }
            }
            VehicleEvent::DesiredSpeed {
                speed_mps,
                duration_s,
            } => {
                self.idm.desired_speed_mps = speed_mps.max(0.0);
                self.desired_until_us = Some(now_us + (duration_s * 1e6) as i64);
            }
            VehicleEvent::AttentionLapse { duration_s } => {
                self.lapse_until_us = Some(now_us + (duration_s * 1e6) as i64);
            }
        }
    }

    fn draw_random_event(&self, re: &RandomEvents, rng: &mut StdRng) -> VehicleEvent {
        let total: f64 = re.weights.iter().sum();
        let mut u = rng.random_range(0.0..total.max(1e-12));
        let mut which = 3;
        for (i, w) in re.weights.iter().enumerate() {
            if u < *w {
                which = i;
                break;
            }
            u -= w;
        }
        match which {
            0 => VehicleEvent::HardBrakeToStop {
                decel_mps2: rng.random_range(4.0..self.idm.max_decel_mps2.max(4.5)),
                hold_s: rng.random_range(1.0..6.0),
            },
            1 => VehicleEvent::DesiredSpeed {
                speed_mps: self.base_desired_speed_mps * rng.random_range(0.3..0.8),
                duration_s: rng.random_range(3.0..15.0),
            },
            2 => VehicleEvent::DesiredSpeed {
                speed_mps: self.base_desired_speed_mps * rng.random_range(1.1..1.3),
                duration_s: rng.random_range(3.0..15.0),
            },
            _ => VehicleEvent::AttentionLapse {
                duration_s: rng.random_range(0.8..2.5),
            },
        }
    }

    /// Decide this sub-step's acceleration from the current perception of the leader.
    pub fn decide(&mut self, now: Perception, now_us: i64, dt_s: f64, rng: &mut StdRng) {
        while let Some(ev) = self.schedule.get(self.next_event).copied() {
            if ev.at_us > now_us {
                break;
            }
            self.start_event(ev.event, now_us);
            self.next_event += 1;
        }
        if let Some(re) = self.random_events {
            if re.rate_per_s > 0.0 && rng.random::<f64>() < re.rate_per_s * dt_s {
                let ev = self.draw_random_event(&re, rng);
                self.start_event(ev, now_us);
            }
        }
        if self.desired_until_us.is_some_and(|t| now_us >= t) {
            self.idm.desired_speed_mps = self.base_desired_speed_mps;
            self.desired_until_us = None;
        }
        let lapsing = match self.lapse_until_us {
            Some(t) if now_us < t => true,
            Some(_) => {
                self.lapse_until_us = None;
                false
            }
            None => false,
        };
        if !lapsing {
            self.last_attended = now;
        }
        let perceived = self.perception.push(self.last_attended);
        let follow = |v: &Vehicle| {
            idm_accel_mps2(
                v.speed_mps,
                perceived
                    .leader
                    .map(|(gap, lead_v)| (gap, v.speed_mps - lead_v)),
                &v.idm,
            )
        };
        self.accel_mps2 = match self.mode {
            Mode::Parked => 0.0,
            Mode::Follow => follow(self),
            Mode::Braking { decel_mps2, hold_s } => {
                if self.speed_mps <= 0.0 {
                    self.mode = Mode::Holding {
                        until_us: now_us + (hold_s * 1e6) as i64,
                    };
                    0.0
                } else {
                    // Still brakes at least as hard as car-following demands.
                    (-decel_mps2).min(follow(self))
                }
            }
            Mode::Holding { until_us } => {
                if now_us >= until_us {
                    self.mode = Mode::Follow;
                    follow(self).max(0.0)
                } else {
                    0.0
                }
            }
        };
    }

    /// Integrate one sub-step with the decided acceleration (speed never negative).
    pub fn integrate(&mut self, dt_s: f64) {
        let a = self.accel_mps2;
        let v0 = self.speed_mps;
        let v1 = v0 + a * dt_s;
        if v1 >= 0.0 {
            self.position_m += 0.5 * (v0 + v1) * dt_s;
            self.speed_mps = v1;
        } else {
            self.position_m += v0 * v0 / (2.0 * -a);
            self.speed_mps = 0.0;
            self.accel_mps2 = -v0 / dt_s;
        }
    }
}
