//! `gvf-tools plot-replay LOG... --out FIG.png|svg`: a time-series figure of one run of the
//! daemon from its outputs (a replay's OUT or a `--record`; add the input log for the ego
//! speed): ego speed and target, front and rear predictions per gamma with the thresholds,
//! box point counts, controller mode and rear alert level, status bits.

use std::collections::BTreeMap;
use std::path::PathBuf;

use anyhow::{Context, Result};
use msg_types::log::{LogEvent, LogReader};
use msg_types::{AccCommand, EgoState, LcmMessage, RearAlert, SafetyState};
use plotters::style::{RGBColor, BLACK, BLUE, GREEN, MAGENTA, RED};

use crate::exit::usage;
use crate::plot::{write_figure, Panel, Series};

/// Arguments of `gvf-tools plot-replay`.
#[derive(clap::Args, Debug, Clone)]
pub struct PlotReplayArgs {
    /// LCM logs: the daemon's outputs (`replay --out`, `run --record`) and, for the ego
    /// speed, the input log; their messages are merged by log time.
    #[arg(value_name = "LOG", required = true)]
    pub logs: Vec<PathBuf>,
    /// The figure (PNG, or SVG by extension).
    #[arg(long, value_name = "FIG")]
    pub out: PathBuf,
    /// The daemon config of the run, for the thresholds (default: the built-in one).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
}

/// The daemon's state at one tick (NaN: not known).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickSample {
    /// Seconds since the first tick.
    pub t_s: f64,
    /// The newest ego speed at the tick.
    pub ego_speed_mps: f64,
    /// `acc_command_t.target_speed_mps`.
    pub target_speed_mps: f64,
    /// `acc_command_t.mode`.
    pub mode: f64,
    /// `safety_state_t.front_predictions` per gamma.
    pub front: [f64; 3],
    /// `safety_state_t.rear_predictions` per gamma.
    pub rear: [f64; 3],
    /// Points in the front box.
    pub front_points: f64,
    /// Points in the rear box.
    pub rear_points: f64,
    /// `rear_alert_t.level`.
    pub alert_level: f64,
    /// `safety_state_t.status_flags`.
    pub status_flags: i32,
}

const NAN_SAMPLE: TickSample = TickSample {
    t_s: f64::NAN,
    ego_speed_mps: f64::NAN,
    target_speed_mps: f64::NAN,
    mode: f64::NAN,
    front: [f64::NAN; 3],
    rear: [f64::NAN; 3],
    front_points: f64::NAN,
    rear_points: f64::NAN,
    alert_level: f64::NAN,
    status_flags: 0,
};

/// The status bits of `safety_state_t`, in bit order.
const STATUS_BITS: &[(&str, i32)] = &[
    ("stale sensor", SafetyState::STATUS_STALE_SENSOR),
    ("no ego state", SafetyState::STATUS_NO_EGO_STATE),
    ("model fault", SafetyState::STATUS_MODEL_FAULT),
    ("fail-safe", SafetyState::STATUS_FAIL_SAFE),
    ("bad points", SafetyState::STATUS_BAD_POINTS),
    ("no rear track", SafetyState::STATUS_NO_REAR_TRACK),
    ("recovering", SafetyState::STATUS_RECOVERING),
];

/// One sample per tick (per output `utime`), from the messages of `logs` by log time;
/// also the gammas of the safety states.
pub fn samples(logs: &[PathBuf]) -> Result<(Vec<TickSample>, Vec<f32>)> {
    let mut events: Vec<LogEvent> = Vec::new();
    for p in logs {
        let mut r = LogReader::open(p).with_context(|| format!("cannot open {}", p.display()))?;
        let mut ev = LogEvent::default();
        while r
            .next_into(&mut ev)
            .with_context(|| format!("cannot read {}", p.display()))?
        {
            if ev
                .data
                .starts_with(&msg_types::PointCloud::FINGERPRINT.to_be_bytes())
            {
                continue;
            }
            events.push(ev.clone());
        }
    }
    events.sort_by_key(|e| e.utime);
    let mut ticks: BTreeMap<i64, TickSample> = BTreeMap::new();
    let mut gammas = Vec::new();
    let mut ego_speed = f64::NAN;
    for e in &events {
        let fp = msg_types::peek_fingerprint(&e.data);
        if fp == Some(EgoState::FINGERPRINT) {
            if let Ok(m) = EgoState::decode(&e.data) {
                ego_speed = m.speed_mps;
            }
            continue;
        }
        let tick = |t: &mut BTreeMap<i64, TickSample>| {
            let s = t.entry(e.utime).or_insert(NAN_SAMPLE);
            s.ego_speed_mps = ego_speed;
            *s
        };
        if fp == Some(AccCommand::FINGERPRINT) {
            if let Ok(m) = AccCommand::decode(&e.data) {
                let mut s = tick(&mut ticks);
                s.target_speed_mps = m.target_speed_mps;
                s.mode = f64::from(m.mode);
                ticks.insert(e.utime, s);
            }
        } else if fp == Some(SafetyState::FINGERPRINT) {
            if let Ok(m) = SafetyState::decode(&e.data) {
                let mut s = tick(&mut ticks);
                for i in 0..3 {
                    s.front[i] = m.front_predictions.get(i).map_or(f64::NAN, |&v| v.into());
                    s.rear[i] = m.rear_predictions.get(i).map_or(f64::NAN, |&v| v.into());
                }
                s.front_points = f64::from(m.front_points);
                s.rear_points = f64::from(m.rear_points);
                s.status_flags = m.status_flags;
                if gammas.is_empty() {
                    gammas = m.gammas.clone();
                }
                ticks.insert(e.utime, s);
            }
        } else if fp == Some(RearAlert::FINGERPRINT) {
            if let Ok(m) = RearAlert::decode(&e.data) {
                let mut s = tick(&mut ticks);
                s.alert_level = f64::from(m.level);
                ticks.insert(e.utime, s);
            }
        }
    }
    let t0 = ticks.keys().next().copied().unwrap_or(0);
    let out = ticks
        .into_iter()
        .map(|(u, mut s)| {
            s.t_s = (u - t0) as f64 * 1e-6;
            s
        })
        .collect();
    Ok((out, gammas))
}

const GAMMA_COLORS: [RGBColor; 3] = [BLUE, GREEN, MAGENTA];
const GREY: RGBColor = RGBColor(120, 120, 120);

fn predictions<'a>(
    side: &str,
    gammas: &'a [f32],
    thresholds: &[(&str, f32)],
    of: fn(&TickSample) -> [f64; 3],
) -> Panel<'a, TickSample> {
    let mut series: Vec<Series<'a, TickSample>> = (0..3)
        .map(|i| {
            let g = gammas.get(i).map_or(String::new(), |g| format!(" γ={g}"));
            Series::new(
                format!("{side}{g}"),
                GAMMA_COLORS[i],
                move |s: &TickSample| of(s)[i],
            )
        })
        .collect();
    for &(name, v) in thresholds {
        series.push(Series::new(format!("{name} = {v}"), GREY, move |_| {
            f64::from(v)
        }));
    }
    Panel {
        caption: format!("{side} safety predictions"),
        y_label: "prediction".into(),
        series,
        y_range: Some((-0.02, 1.02)),
    }
}

/// Runs `gvf-tools plot-replay`.
pub fn run(args: &PlotReplayArgs) -> Result<()> {
    let config = crate::export::vehicle_config(args.config.as_deref())?;
    let (samples, gammas) = samples(&args.logs)?;
    if samples.is_empty() {
        usage!("no ACC_COMMAND, SAFETY_STATE or REAR_ALERT in the logs: nothing to plot (give the daemon's output log)");
    }
    let has_ego = samples.iter().any(|s| s.ego_speed_mps.is_finite());
    let c = &config.controller;
    let a = &config.rear_alert;
    let mut status_series: Vec<Series<'_, TickSample>> = Vec::new();
    for (i, &(name, bit)) in STATUS_BITS.iter().enumerate() {
        let colors = [
            RED,
            BLUE,
            MAGENTA,
            BLACK,
            GREEN,
            GREY,
            RGBColor(200, 120, 0),
        ];
        status_series.push(Series::new(name, colors[i], move |s: &TickSample| {
            if s.status_flags & bit != 0 {
                i as f64
            } else {
                f64::NAN
            }
        }));
    }
    let panels = [
        Panel {
            caption: if has_ego {
                "speed".into()
            } else {
                "target speed (no EGO_STATE in the logs: add the input log for the ego)".into()
            },
            y_label: "m/s".into(),
            series: vec![
                Series::new("ego speed", BLACK, |s: &TickSample| s.ego_speed_mps),
                Series::new("target (ACC_COMMAND)", RED, |s: &TickSample| {
                    s.target_speed_mps
                }),
            ],
            y_range: None,
        },
        predictions(
            "front",
            &gammas,
            &[("β1", c.beta1), ("β2", c.beta2)],
            |s| s.front,
        ),
        predictions(
            "rear",
            &gammas,
            &[("caution", a.caution_below), ("danger", a.danger_below)],
            |s| s.rear,
        ),
        Panel {
            caption: "points in the safety boxes".into(),
            y_label: "points".into(),
            series: vec![
                Series::new("front box", BLUE, |s: &TickSample| s.front_points),
                Series::new("rear box", GREEN, |s: &TickSample| s.rear_points),
            ],
            y_range: None,
        },
        Panel {
            caption: "mode (0 cruise, 1 decelerate, 2 hold, 3 fail-safe), rear alert (0 none, 1 caution, 2 danger)".into(),
            y_label: "level".into(),
            series: vec![
                Series::new("controller mode", BLUE, |s: &TickSample| s.mode),
                Series::new("rear alert", RED, |s: &TickSample| s.alert_level),
            ],
            y_range: Some((-0.2, 3.2)),
        },
        Panel {
            caption: "status bits (a line where set; bit index on the y axis)".into(),
            y_label: "bit".into(),
            series: status_series,
            y_range: Some((-0.5, STATUS_BITS.len() as f64 - 0.5)),
        },
    ];
    write_figure(&args.out, (1200, 1800), &samples, |s| s.t_s, &panels)?;
    println!(
        "plot-replay: {} ticks over {:.2} s -> {}",
        samples.len(),
        samples.last().map_or(0.0, |s| s.t_s),
        args.out.display()
    );
    Ok(())
}
