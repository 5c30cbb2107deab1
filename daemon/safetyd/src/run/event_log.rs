//! The run's event log: after each tick, the [`TickLoop`](crate::run::TickLoop) hands the
//! [`EventLog`] the pipeline's latch and supervisor state and the receive-side counters; it
//! compares them with the previous tick's and logs one `tracing` line per state change, bursts
//! of bad input at most once per [`BURST_LOG_INTERVAL_US`] per kind, and (live) a periodic
//! health line. It only reads: nothing it does feeds an output, and a tick without an event
//! allocates nothing.

use std::fmt;

use gvf_core::control::{status, SupervisorOutput};

use crate::config::Config;
use crate::input::{InputCounters, InputCounts, Name};
use crate::output::Telemetry;
use crate::stages::{LatchOutput, Pipeline, TickCounts};

/// A kind of bad input is logged at most once per this long (tick time), µs.
pub const BURST_LOG_INTERVAL_US: i64 = 10_000_000;

/// A kind of input counted on the receive side and logged in bursts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BurstKind {
    /// Malformed: wrong fingerprint.
    BadFingerprint,
    /// Malformed: truncated payload.
    Truncated,
    /// Malformed: inconsistent payload (or a cloud over `max_points_per_cloud`).
    Inconsistent,
    /// A message on a channel the daemon does not consume.
    UnknownChannel,
    /// A cloud from a sensor id (or kind) not in the config.
    UnknownSensor,
}

const BURST_KINDS: [BurstKind; 5] = [
    BurstKind::BadFingerprint,
    BurstKind::Truncated,
    BurstKind::Inconsistent,
    BurstKind::UnknownChannel,
    BurstKind::UnknownSensor,
];

impl BurstKind {
    fn count(self, c: &InputCounts) -> u64 {
        match self {
            BurstKind::BadFingerprint => c.bad_fingerprint,
            BurstKind::Truncated => c.truncated,
            BurstKind::Inconsistent => c.inconsistent,
            BurstKind::UnknownChannel => c.unknown_channel,
            BurstKind::UnknownSensor => c.unknown_sensor,
        }
    }

    /// The malformed kind's name, as `monitor_stats_t` counts it.
    fn malformed_kind(self) -> Option<&'static str> {
        match self {
            BurstKind::BadFingerprint => Some("bad_fingerprint"),
            BurstKind::Truncated => Some("truncated"),
            BurstKind::Inconsistent => Some("inconsistent"),
            BurstKind::UnknownChannel | BurstKind::UnknownSensor => None,
        }
    }
}

/// Why fail-safe was entered: the stale sensors, a stale ego state, a model fault.
#[derive(Debug, Clone, Copy)]
pub struct Cause<'a> {
    sensor_ids: &'a [String],
    /// Bit `i`: configured sensor `i` is stale (or never reported) for the supervisor.
    stale_sensors: &'a [bool],
    ego_stale: bool,
    model_fault: bool,
}

impl fmt::Display for Cause<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut sep = "";
        for (id, _) in self
            .sensor_ids
            .iter()
            .zip(self.stale_sensors)
            .filter(|(_, &stale)| stale)
        {
            write!(f, "{sep}sensor {id} stale")?;
            sep = ", ";
        }
        if self.ego_stale {
            write!(f, "{sep}ego state stale")?;
            sep = ", ";
        }
        if self.model_fault {
            write!(f, "{sep}model fault")?;
        }
        Ok(())
    }
}

/// One state change (or burst, or health line) the event log reports.
#[derive(Debug, Clone, Copy)]
pub enum Event<'a> {
    /// A configured sensor's data became older than `fail_safe.sensor_stale_ms`;
    /// `age_us: None`: it has not reported since the run started that long ago.
    SensorStale {
        /// Its configured id.
        sensor: &'a str,
        /// Age of its latest data, µs.
        age_us: Option<i64>,
    },
    /// A stale sensor's data is fresh again.
    SensorFresh {
        /// Its configured id.
        sensor: &'a str,
        /// Age of its latest data, µs.
        age_us: i64,
        /// How long it was stale, µs.
        stale_for_us: i64,
    },
    /// The ego state became older than `fail_safe.ego_stale_ms` (`None`: never received).
    EgoStale {
        /// Age of the latest ego state, µs.
        age_us: Option<i64>,
    },
    /// The ego state is fresh again.
    EgoFresh {
        /// Age of the latest ego state, µs.
        age_us: i64,
        /// How long it was stale, µs.
        stale_for_us: i64,
    },
    /// The supervisor entered fail-safe.
    FailSafeEntered {
        /// Why.
        cause: Cause<'a>,
    },
    /// The supervisor left fail-safe.
    FailSafeLeft {
        /// The healthy ticks it took (`fail_safe.recovery_ticks`).
        healthy_ticks: u32,
        /// How long it was in fail-safe (from the run's first tick if it never left), µs.
        fail_safe_for_us: i64,
    },
    /// A model failed or produced a non-finite value.
    ModelFault,
    /// The models are healthy again.
    ModelFaultCleared {
        /// Ticks the fault lasted.
        fault_ticks: u64,
    },
    /// The quality monitor flagged the predictions unreliable (`STATUS_PREDICTIONS_UNRELIABLE`).
    PredictionsUnreliable,
    /// The flag cleared.
    PredictionsReliable {
        /// How long it was set, µs.
        unreliable_for_us: i64,
    },
    /// Bad input messages of one kind since the last line of that kind.
    Burst {
        /// Which kind.
        kind: BurstKind,
        /// How many since the last line.
        count: u64,
        /// The first unknown channel or sensor id among them (`None` for malformed ones).
        first: Option<Name>,
    },
    /// The periodic health summary (live runs).
    Health(Health),
}

/// The health line's numbers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Health {
    /// Ticks run.
    pub ticks: u64,
    /// Deadline misses.
    pub deadline_misses: u64,
    /// Input messages received.
    pub received: u64,
    /// Input messages dropped (hand-over and latch queues).
    pub dropped: u64,
    /// Malformed input messages.
    pub malformed: u64,
    /// Fail-safe now.
    pub fail_safe: bool,
    /// Tick compute p99 since the start, µs.
    pub tick_compute_p99_us: i64,
}

fn ms(us: i64) -> f64 {
    us as f64 * 1e-3
}

impl Event<'_> {
    /// Log the event of the tick at `utime` (tick time, µs; log time in a replay) as one
    /// `tracing` line (target `gvf_safetyd::events`).
    pub fn log(&self, utime: i64) {
        match *self {
            Event::SensorStale {
                sensor,
                age_us: Some(age_us),
            } => {
                tracing::warn!(target: "gvf_safetyd::events", utime, sensor, age_ms = ms(age_us), "sensor stale")
            }
            Event::SensorStale {
                sensor,
                age_us: None,
            } => {
                tracing::warn!(target: "gvf_safetyd::events", utime, sensor, "sensor stale: no data since the start")
            }
            Event::SensorFresh {
                sensor,
                age_us,
                stale_for_us,
            } => tracing::info!(
                target: "gvf_safetyd::events", utime,
                sensor,
                age_ms = ms(age_us),
                stale_for_ms = ms(stale_for_us),
                "sensor fresh again"
            ),
            Event::EgoStale {
                age_us: Some(age_us),
            } => {
                tracing::warn!(target: "gvf_safetyd::events", utime, age_ms = ms(age_us), "ego state stale")
            }
            Event::EgoStale { age_us: None } => {
                tracing::warn!(target: "gvf_safetyd::events", utime, "ego state stale: none since the start")
            }
            Event::EgoFresh {
                age_us,
                stale_for_us,
            } => tracing::info!(
                target: "gvf_safetyd::events", utime,
                age_ms = ms(age_us),
                stale_for_ms = ms(stale_for_us),
                "ego state fresh again"
            ),
            Event::FailSafeEntered { cause } => {
                tracing::warn!(target: "gvf_safetyd::events", utime, cause = %cause, "fail-safe entered")
            }
            Event::FailSafeLeft {
                healthy_ticks,
                fail_safe_for_us,
            } => tracing::info!(
                target: "gvf_safetyd::events", utime,
                healthy_ticks,
                fail_safe_for_ms = ms(fail_safe_for_us),
                "fail-safe left: recovered"
            ),
            Event::ModelFault => {
                tracing::warn!(target: "gvf_safetyd::events", utime, "model fault")
            }
            Event::ModelFaultCleared { fault_ticks } => {
                tracing::info!(target: "gvf_safetyd::events", utime, fault_ticks, "model fault cleared")
            }
            Event::PredictionsUnreliable => tracing::warn!(
                target: "gvf_safetyd::events",
                utime,
                "predictions unreliable: worse than the model cards say (see GVF_QUALITY)"
            ),
            Event::PredictionsReliable { unreliable_for_us } => tracing::info!(
                target: "gvf_safetyd::events",
                utime,
                unreliable_for_ms = unreliable_for_us / 1000,
                "predictions reliable again"
            ),
            Event::Burst { kind, count, first } => {
                let first = first.as_ref().map_or("", Name::as_str);
                match kind {
                    // Foreign traffic is normal on a shared bus: info, not a warning.
                    BurstKind::UnknownChannel => tracing::info!(
                        target: "gvf_safetyd::events", utime,
                        count,
                        first_channel = first,
                        "messages on unknown channels"
                    ),
                    BurstKind::UnknownSensor => tracing::warn!(
                        target: "gvf_safetyd::events", utime,
                        count,
                        first_sensor = first,
                        "clouds from unknown sensors"
                    ),
                    _ => tracing::warn!(
                        target: "gvf_safetyd::events", utime,
                        kind = kind.malformed_kind().unwrap_or_default(),
                        count,
                        "malformed input messages"
                    ),
                }
            }
            Event::Health(h) => tracing::info!(
                target: "gvf_safetyd::events", utime,
                ticks = h.ticks,
                deadline_misses = h.deadline_misses,
                received = h.received,
                dropped = h.dropped,
                malformed = h.malformed,
                fail_safe = h.fail_safe,
                tick_compute_p99_us = h.tick_compute_p99_us,
                "health"
            ),
        }
    }
}

/// A burst counter: the count at the last line and when the next may be written.
#[derive(Debug, Clone, Copy, Default)]
struct Burst {
    logged: u64,
    next_line_us: i64,
}

/// Where the first unknown channel and sensor id come from ([`InputCounters`] in a run).
pub trait FirstNames {
    /// The first unknown name of `kind` since the last call.
    fn take_first(&self, kind: BurstKind) -> Option<Name>;
}

impl FirstNames for InputCounters {
    fn take_first(&self, kind: BurstKind) -> Option<Name> {
        match kind {
            BurstKind::UnknownChannel => self.first_unknown_channel.take(),
            BurstKind::UnknownSensor => self.first_unknown_sensor.take(),
            _ => None,
        }
    }
}

/// One tick's state, as the event log compares it.
#[derive(Debug, Clone, Copy)]
pub struct Observed<'a> {
    /// Tick time, µs.
    pub now_us: i64,
    /// The latch's output.
    pub latched: &'a LatchOutput,
    /// The supervisor's decision.
    pub supervisor: &'a SupervisorOutput,
    /// The receive-side counters.
    pub input: &'a InputCounts,
    /// The quality monitor's flag.
    pub unreliable: bool,
}

/// The state-change detector (see the module header). All its state is allocated in
/// [`EventLog::new`].
#[derive(Debug)]
pub struct EventLog {
    sensor_ids: Vec<String>,
    sensor_stale_us: i64,
    ego_stale_us: i64,
    recovery_ticks: u32,
    health_period_us: i64,
    first_tick_us: Option<i64>,
    /// When each sensor went stale (for the stale line), `None` while fresh.
    sensor_stale_since_us: Vec<Option<i64>>,
    /// Scratch for the fail-safe cause: each sensor stale for the supervisor this tick.
    cause_sensors: Vec<bool>,
    ego_stale_since_us: Option<i64>,
    fail_safe_since_us: Option<i64>,
    /// The supervisor's state after the last tick.
    fail_safe: bool,
    fault_ticks: u64,
    unreliable_since_us: Option<i64>,
    bursts: [Burst; 5],
    next_health_us: i64,
}

impl EventLog {
    /// An event log for `config`'s sensors and limits; with `health`, the periodic health line
    /// every `telemetry.health_log_period_s` (0: none).
    pub fn new(config: &Config, health: bool) -> Self {
        let p = config.supervisor_params();
        let n = config.sensors.len();
        Self {
            sensor_ids: config.sensors.iter().map(|s| s.id.clone()).collect(),
            sensor_stale_us: p.sensor_stale_us,
            ego_stale_us: p.ego_stale_us,
            recovery_ticks: p.recovery_ticks,
            health_period_us: if health {
                (config.telemetry.health_log_period_s * 1e6).round() as i64
            } else {
                0
            },
            first_tick_us: None,
            sensor_stale_since_us: vec![None; n],
            cause_sensors: vec![false; n],
            ego_stale_since_us: None,
            // The supervisor starts in fail-safe.
            fail_safe_since_us: None,
            fail_safe: true,
            fault_ticks: 0,
            unreliable_since_us: None,
            bursts: [Burst::default(); 5],
            next_health_us: 0,
        }
    }

    /// After a run's tick: log what changed since the last one.
    pub fn after_tick(&mut self, now_us: i64, pipeline: &Pipeline, counters: &InputCounters) {
        let input = counters.snapshot();
        let seen = Observed {
            now_us,
            latched: pipeline.latched(),
            supervisor: pipeline.supervisor_output(),
            input: &input,
            unreliable: pipeline.quality().unreliable,
        };
        self.observe(&seen, counters, &mut |e| e.log(now_us));
    }

    /// Log the health line (when [`Self::health_due`]).
    pub fn health(
        &self,
        now_us: i64,
        counts: &TickCounts,
        input: &InputCounts,
        deadline_misses: u64,
        telemetry: &Telemetry,
    ) {
        let h = &telemetry.tick_compute.hist;
        Event::Health(Health {
            ticks: counts.ticks,
            deadline_misses,
            received: input.received,
            dropped: input.dropped + counts.latch_dropped,
            malformed: input.malformed(),
            fail_safe: self.fail_safe,
            tick_compute_p99_us: if h.is_empty() {
                0
            } else {
                h.value_at_quantile(0.99) as i64
            },
        })
        .log(now_us);
    }

    /// Whether a health line is due at `now_us` (then the next is scheduled).
    pub fn health_due(&mut self, now_us: i64) -> bool {
        if self.health_period_us <= 0 {
            return false;
        }
        let first = *self.first_tick_us.get_or_insert(now_us);
        if self.next_health_us == 0 {
            self.next_health_us = first + self.health_period_us;
        }
        if now_us < self.next_health_us {
            return false;
        }
        let behind = (now_us - self.next_health_us) / self.health_period_us + 1;
        self.next_health_us += behind * self.health_period_us;
        true
    }

    /// Compare `seen` with the previous tick and hand each event to `emit` (sensor and ego
    /// changes first, so the fail-safe line follows the staleness that caused it).
    pub fn observe(
        &mut self,
        seen: &Observed<'_>,
        names: &dyn FirstNames,
        emit: &mut dyn FnMut(Event<'_>),
    ) {
        let now_us = seen.now_us;
        let first_us = *self.first_tick_us.get_or_insert(now_us);
        let since_start_us = now_us.saturating_sub(first_us);
        for (i, latched) in seen.latched.clouds.iter().enumerate() {
            let Some(since) = self.sensor_stale_since_us.get_mut(i) else {
                break;
            };
            let sensor = self.sensor_ids[i].as_str();
            let age_us = latched.as_ref().map(|l| now_us.saturating_sub(l.recv_us));
            self.cause_sensors[i] = age_us.is_none_or(|a| a > self.sensor_stale_us);
            // Data that never came is stale once the run is older than the limit.
            let stale = age_us.unwrap_or(since_start_us) > self.sensor_stale_us;
            match (*since, stale) {
                (None, true) => {
                    *since = Some(now_us);
                    emit(Event::SensorStale { sensor, age_us });
                }
                (Some(from_us), false) => {
                    *since = None;
                    emit(Event::SensorFresh {
                        sensor,
                        age_us: age_us.unwrap_or_default(),
                        stale_for_us: now_us - from_us,
                    });
                }
                _ => {}
            }
        }
        let ego_age_us = seen.latched.ego_age_us;
        let ego_stale = ego_age_us.unwrap_or(since_start_us) > self.ego_stale_us;
        match (self.ego_stale_since_us, ego_stale) {
            (None, true) => {
                self.ego_stale_since_us = Some(now_us);
                emit(Event::EgoStale { age_us: ego_age_us });
            }
            (Some(from_us), false) => {
                self.ego_stale_since_us = None;
                emit(Event::EgoFresh {
                    age_us: ego_age_us.unwrap_or_default(),
                    stale_for_us: now_us - from_us,
                });
            }
            _ => {}
        }
        let sup = seen.supervisor;
        self.fail_safe = sup.fail_safe;
        let model_fault = sup.status_flags & status::MODEL_FAULT != 0;
        if model_fault {
            if self.fault_ticks == 0 {
                emit(Event::ModelFault);
            }
            self.fault_ticks += 1;
        } else if self.fault_ticks > 0 {
            emit(Event::ModelFaultCleared {
                fault_ticks: self.fault_ticks,
            });
            self.fault_ticks = 0;
        }
        match (self.unreliable_since_us, seen.unreliable) {
            (None, true) => {
                self.unreliable_since_us = Some(now_us);
                emit(Event::PredictionsUnreliable);
            }
            (Some(from_us), false) => {
                self.unreliable_since_us = None;
                emit(Event::PredictionsReliable {
                    unreliable_for_us: now_us - from_us,
                });
            }
            _ => {}
        }
        if sup.entered {
            self.fail_safe_since_us = Some(now_us);
            emit(Event::FailSafeEntered {
                cause: Cause {
                    sensor_ids: &self.sensor_ids,
                    stale_sensors: if sup.status_flags & status::STALE_SENSOR != 0 {
                        &self.cause_sensors
                    } else {
                        &[]
                    },
                    ego_stale: sup.status_flags & status::NO_EGO_STATE != 0,
                    model_fault,
                },
            });
        }
        if sup.recovered {
            let from_us = self.fail_safe_since_us.take().unwrap_or(first_us);
            emit(Event::FailSafeLeft {
                healthy_ticks: self.recovery_ticks,
                fail_safe_for_us: now_us - from_us,
            });
        }
        for (kind, burst) in BURST_KINDS.iter().zip(&mut self.bursts) {
            let count = kind.count(seen.input);
            if count > burst.logged && now_us >= burst.next_line_us {
                emit(Event::Burst {
                    kind: *kind,
                    count: count - burst.logged,
                    first: names.take_first(*kind),
                });
                burst.logged = count;
                burst.next_line_us = now_us.saturating_add(BURST_LOG_INTERVAL_US);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::stages::LatchedCloud;

    const TICK_US: i64 = 50_000;

    /// An event with its borrowed parts written out, to compare.
    fn text(e: &Event<'_>) -> String {
        match e {
            Event::FailSafeEntered { cause } => format!("FailSafeEntered({cause})"),
            Event::Burst { kind, count, first } => format!(
                "Burst({kind:?}, {count}, {:?})",
                first.as_ref().map(Name::as_str)
            ),
            other => format!("{other:?}"),
        }
    }

    struct Names(std::cell::RefCell<Vec<&'static str>>);

    impl FirstNames for Names {
        fn take_first(&self, kind: BurstKind) -> Option<Name> {
            match kind {
                BurstKind::UnknownChannel => self.0.borrow_mut().pop().map(Name::new),
                _ => None,
            }
        }
    }

    /// A run of ticks on the default config (two radars), each tick built by the test.
    struct Rig {
        log: EventLog,
        latched: LatchOutput,
        sup: SupervisorOutput,
        input: InputCounts,
        names: Names,
        unreliable: bool,
    }

    impl Rig {
        fn new() -> Self {
            let c = Config::default();
            assert_eq!(c.sensors.len(), 2);
            Self {
                log: EventLog::new(&c, false),
                latched: LatchOutput {
                    clouds: vec![None, None],
                    ..LatchOutput::default()
                },
                sup: SupervisorOutput {
                    fail_safe: true,
                    ..SupervisorOutput::default()
                },
                input: InputCounts::default(),
                names: Names(Default::default()),
                unreliable: false,
            }
        }

        /// Sensors and ego state heard at `recv`, supervisor healthy.
        fn heard(&mut self, tick: i64, sensors: [bool; 2], ego: bool) {
            let now = tick * TICK_US;
            for (slot, heard) in self.latched.clouds.iter_mut().zip(sensors) {
                if heard {
                    *slot = Some(LatchedCloud {
                        recv_us: now - 1_000,
                        ..LatchedCloud::default()
                    });
                }
            }
            if ego {
                self.latched.ego = Some(Default::default());
                self.latched.ego_age_us = Some(1_000);
            } else if let Some(a) = self.latched.ego_age_us.as_mut() {
                *a += TICK_US;
            }
        }

        fn tick(&mut self, tick: i64) -> Vec<String> {
            let seen = Observed {
                now_us: tick * TICK_US,
                latched: &self.latched,
                supervisor: &self.sup,
                input: &self.input,
                unreliable: self.unreliable,
            };
            let mut out = Vec::new();
            self.log
                .observe(&seen, &self.names, &mut |e| out.push(text(&e)));
            self.sup.entered = false;
            self.sup.recovered = false;
            out
        }
    }

    #[test]
    fn a_sensor_goes_stale_and_fresh_again_with_its_age() {
        let mut r = Rig::new();
        r.heard(0, [true, true], true);
        assert!(r.tick(0).is_empty());
        // radar_rear stops: its data ages 49 ms per tick from 1 ms; stale past 200 ms.
        let mut lines = Vec::new();
        for k in 1..=5 {
            r.heard(k, [true, false], true);
            lines.push(r.tick(k));
        }
        assert!(lines[..3].iter().all(Vec::is_empty), "{lines:?}");
        assert_eq!(
            lines[3],
            ["SensorStale { sensor: \"radar_rear\", age_us: Some(201000) }"]
        );
        assert!(lines[4].is_empty(), "one line per change: {lines:?}");
        r.heard(6, [true, true], true);
        assert_eq!(
            r.tick(6),
            ["SensorFresh { sensor: \"radar_rear\", age_us: 1000, stale_for_us: 100000 }"]
        );
    }

    #[test]
    fn inputs_that_never_come_are_stale_once_the_run_is_older_than_the_limit() {
        let mut r = Rig::new();
        for k in 0..4 {
            assert!(r.tick(k).is_empty(), "tick {k}");
        }
        assert_eq!(
            r.tick(5),
            [
                "SensorStale { sensor: \"radar_front\", age_us: None }",
                "SensorStale { sensor: \"radar_rear\", age_us: None }",
                "EgoStale { age_us: None }",
            ]
        );
        assert!(r.tick(6).is_empty());
    }

    #[test]
    fn fail_safe_entry_names_its_cause_and_the_exit_its_hysteresis() {
        let mut r = Rig::new();
        r.heard(0, [true, true], true);
        r.tick(0);
        r.sup.recovered = true;
        r.sup.fail_safe = false;
        assert_eq!(
            r.tick(1),
            ["FailSafeLeft { healthy_ticks: 4, fail_safe_for_us: 50000 }"]
        );
        // The ego state stops; the supervisor calls it stale on tick 5.
        for k in 2..=4 {
            r.heard(k, [true, true], false);
            assert!(r.tick(k).is_empty(), "tick {k}");
        }
        r.heard(5, [true, true], false);
        r.sup.entered = true;
        r.sup.fail_safe = true;
        r.sup.status_flags = status::NO_EGO_STATE | status::FAIL_SAFE;
        assert_eq!(
            r.tick(5),
            [
                "EgoStale { age_us: Some(201000) }",
                "FailSafeEntered(ego state stale)"
            ]
        );
        // Back, then healthy for the recovery ticks.
        r.sup.status_flags = status::FAIL_SAFE | status::RECOVERING;
        r.heard(6, [true, true], true);
        assert_eq!(
            r.tick(6),
            ["EgoFresh { age_us: 1000, stale_for_us: 50000 }"]
        );
        r.sup.recovered = true;
        r.sup.fail_safe = false;
        r.sup.status_flags = 0;
        r.heard(10, [true, true], true);
        assert_eq!(
            r.tick(10),
            ["FailSafeLeft { healthy_ticks: 4, fail_safe_for_us: 250000 }"]
        );
    }

    #[test]
    fn the_cause_lists_every_stale_sensor_and_a_model_fault() {
        let mut r = Rig::new();
        r.heard(0, [true, false], true);
        r.sup.entered = true;
        r.sup.status_flags = status::STALE_SENSOR | status::MODEL_FAULT | status::FAIL_SAFE;
        assert_eq!(
            r.tick(0),
            [
                "ModelFault",
                "FailSafeEntered(sensor radar_rear stale, model fault)"
            ]
        );
        r.sup.status_flags = status::STALE_SENSOR | status::MODEL_FAULT | status::FAIL_SAFE;
        assert!(r.tick(1).is_empty());
        r.sup.status_flags = status::STALE_SENSOR | status::FAIL_SAFE;
        assert_eq!(r.tick(2), ["ModelFaultCleared { fault_ticks: 2 }"]);
    }

    #[test]
    fn bursts_are_rate_limited_with_the_count_since_the_last_line() {
        let mut r = Rig::new();
        r.heard(0, [true, true], true);
        r.names.0.borrow_mut().push("ROGUE");
        r.input.unknown_channel = 3;
        r.input.truncated = 1;
        assert_eq!(
            r.tick(0),
            [
                "Burst(Truncated, 1, None)",
                "Burst(UnknownChannel, 3, Some(\"ROGUE\"))"
            ]
        );
        // More within the interval: counted, not logged.
        let per_interval = BURST_LOG_INTERVAL_US / TICK_US;
        for k in 1..per_interval {
            r.heard(k, [true, true], true);
            r.input.unknown_channel += 2;
            assert!(r.tick(k).is_empty(), "tick {k}");
        }
        r.heard(per_interval, [true, true], true);
        r.names.0.borrow_mut().push("OTHER");
        assert_eq!(
            r.tick(per_interval),
            [format!(
                "Burst(UnknownChannel, {}, Some(\"OTHER\"))",
                2 * (per_interval - 1)
            )]
        );
        // Quiet: nothing more.
        r.heard(per_interval * 3, [true, true], true);
        assert!(r.tick(per_interval * 3).is_empty());
    }

    #[test]
    fn the_health_line_is_due_once_per_period_and_only_when_asked_for() {
        let mut c = Config::default();
        c.telemetry.health_log_period_s = 1.0;
        let mut log = EventLog::new(&c, true);
        let due: Vec<i64> = (0..=60)
            .map(|k| k * TICK_US)
            .filter(|&t| log.health_due(t))
            .collect();
        assert_eq!(due, [1_000_000, 2_000_000, 3_000_000]);
        assert!(!EventLog::new(&c, false).health_due(5_000_000));
        c.telemetry.health_log_period_s = 0.0;
        let mut off = EventLog::new(&c, true);
        assert!((0..100).all(|k| !off.health_due(k * TICK_US)));
    }

    #[test]
    fn the_unreliable_flag_logs_once_when_set_and_once_when_cleared() {
        let mut r = Rig::new();
        let tick = |r: &mut Rig, k: i64| {
            r.heard(k, [true, true], true);
            r.tick(k)
        };
        tick(&mut r, 0);
        r.unreliable = true;
        assert_eq!(tick(&mut r, 1), ["PredictionsUnreliable"]);
        assert!(tick(&mut r, 2).is_empty());
        r.unreliable = false;
        assert_eq!(
            tick(&mut r, 5),
            ["PredictionsReliable { unreliable_for_us: 200000 }"]
        );
        assert!(tick(&mut r, 6).is_empty());
    }
}
