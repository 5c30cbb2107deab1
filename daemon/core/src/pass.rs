//! The one pass over each cloud's points: transform, count, nearest objects.
//!
//! Per point: transform by the sensor extrinsics into the vehicle frame, count
//! non-finite points (NaN/Inf in any transformed coordinate; they are in no box),
//! count points inside the front and rear safety boxes ([`crate::zones`], inclusive
//! faces), and keep the nearest few corridor points in front of the front bumper
//! and behind the rear bumper.
//!
//! The hot loop works on structure-of-arrays f32 input with branchless counting and
//! masked minima keyed on the range bits (integer minima; ranges are ≥ +0, so their
//! bit patterns order like the values). It exists twice: in plain Rust for
//! auto-vectorisation (the baseline build) and with AVX2 intrinsics (`pass/avx2.rs`, 8 points
//! per step), dispatched at run time once per cloud. The loop keeps one corridor
//! minimum per 128-point sub-block per side; corridor candidates are then collected by
//! a scalar re-scan of at most [`CANDIDATES`] sub-blocks per side, those with the
//! smallest minima (the nearest points can only be there), nearest first. A cloud of at
//! most one sub-block (radar) keeps every point's keys from the loop instead and takes
//! its candidates from them. Transform, counts and keys use the same f32 operations on
//! every path, so the candidates see exactly the ranges the vector loop saw.
//!
//! **Outlier rule (nearest object):** the [`CANDIDATES`] nearest corridor points per
//! side are kept (over all clouds of the tick); the nearest object is the nearest
//! candidate that has at least `min_cluster_points − 1` further candidates within
//! `cluster_tolerance_m` of its range, or at least `radar_min_cluster_points` radar
//! candidates there. A single stray LIDAR return (rain, dust) therefore never becomes
//! the nearest object; up to `CANDIDATES − min_cluster_points` isolated outliers nearer
//! than a real object are skipped. Radar reports one detection per vehicle at long
//! range, so by default a single radar detection is an object: radar clutter is left to
//! the tracker's gate ([`crate::tracker`]). Radar doppler of the points in the chosen cluster gives a measured
//! range rate (line-of-sight corrected, see [`NearestObject::range_rate_mps`]).

use nalgebra::{Matrix3, Vector3};

use crate::cloud::{CloudError, CloudView, SensorKind};
use crate::geometry::VehicleGeometry;
use crate::zones::{front_box, rear_box, AxisBox, CorridorParams, ZoneParams};

#[cfg(target_arch = "x86_64")]
mod avx2;

/// Number of nearest corridor points kept per side for the outlier rule.
pub const CANDIDATES: usize = 8;
/// Corridor minima are kept per sub-block of this many points; the re-scan only
/// revisits the sub-blocks that can contain one of the nearest points.
const SUB: usize = 128;
/// Doppler is only converted to a longitudinal rate when the line of sight is
/// within 60° of the x axis (|cos| ≥ 0.5).
const MIN_LOS_COS: f32 = 0.5;

/// One corridor point kept as a candidate.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Candidate {
    range_m: f32,
    /// Longitudinal range rate from doppler, NaN when unavailable.
    rate_mps: f32,
    /// From a radar cloud (one detection per vehicle is normal for radar at range).
    radar: bool,
}

/// Fixed-capacity ascending list of the nearest candidates.
#[derive(Debug, Clone, Copy)]
struct Candidates {
    items: [Candidate; CANDIDATES],
    len: usize,
}

impl Candidates {
    const EMPTY: Candidate = Candidate {
        range_m: f32::INFINITY,
        rate_mps: f32::NAN,
        radar: false,
    };

    fn new() -> Self {
        Self {
            items: [Self::EMPTY; CANDIDATES],
            len: 0,
        }
    }

    fn clear(&mut self) {
        self.len = 0;
        self.items = [Self::EMPTY; CANDIDATES];
    }

    /// A point must be strictly nearer than this to enter the list.
    #[inline(always)]
    fn threshold_m(&self) -> f32 {
        if self.len < CANDIDATES {
            f32::INFINITY
        } else {
            self.items[CANDIDATES - 1].range_m
        }
    }

    fn insert(&mut self, c: Candidate) {
        if c.range_m >= self.threshold_m() {
            return;
        }
        let mut i = self.len.min(CANDIDATES - 1);
        while i > 0 && self.items[i - 1].range_m > c.range_m {
            self.items[i] = self.items[i - 1];
            i -= 1;
        }
        self.items[i] = c;
        if self.len < CANDIDATES {
            self.len += 1;
        }
    }

    fn select(&self, corridor: &CorridorParams) -> Option<NearestObject> {
        let tolerance_m = corridor.cluster_tolerance_m;
        let need = corridor.min_cluster_points.clamp(1, CANDIDATES as u32);
        let need_radar = corridor
            .radar_min_cluster_points
            .clamp(1, CANDIDATES as u32);
        let items = &self.items[..self.len];
        for (i, first) in items.iter().enumerate() {
            let cluster = items[i..]
                .iter()
                .take_while(|c| c.range_m - first.range_m <= tolerance_m);
            let (mut n, mut n_radar, mut n_rate, mut rate_sum) = (0u32, 0u32, 0u32, 0.0f32);
            for c in cluster {
                n += 1;
                n_radar += u32::from(c.radar);
                if c.rate_mps.is_finite() {
                    n_rate += 1;
                    rate_sum += c.rate_mps;
                }
            }
            if n >= need || n_radar >= need_radar {
                return Some(NearestObject {
                    range_m: first.range_m,
                    range_rate_mps: (n_rate > 0).then(|| rate_sum / n_rate as f32),
                    points: n,
                });
            }
        }
        None
    }
}

/// The [`CANDIDATES`] sub-blocks of a cloud with the smallest corridor minima (by
/// range bits), ascending. The K nearest points of the cloud all lie in these blocks:
/// a block holding one of them has its minimum at most that point's range, and at
/// most K blocks can have a minimum that small.
#[derive(Debug, Clone, Copy)]
struct BlockList {
    /// (minimum range bits, first point index).
    items: [(u32, usize); CANDIDATES],
    len: usize,
}

impl BlockList {
    fn new() -> Self {
        Self {
            items: [(u32::MAX, 0); CANDIDATES],
            len: 0,
        }
    }

    #[inline]
    fn threshold_bits(&self) -> u32 {
        if self.len < CANDIDATES {
            u32::MAX
        } else {
            self.items[CANDIDATES - 1].0
        }
    }

    fn insert(&mut self, bits: u32, start: usize) {
        if bits >= self.threshold_bits() {
            return;
        }
        let mut i = self.len.min(CANDIDATES - 1);
        while i > 0 && self.items[i - 1].0 > bits {
            self.items[i] = self.items[i - 1];
            i -= 1;
        }
        self.items[i] = (bits, start);
        if self.len < CANDIDATES {
            self.len += 1;
        }
    }
}

/// Nearest object found in the lane corridor on one side.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NearestObject {
    /// Distance from the bumper (front bumper for front, rear bumper for rear), metres, ≥ 0.
    pub range_m: f32,
    /// Range rate (d range / dt, negative = gap closing) from the radar doppler of the
    /// cluster's radar points: doppler / cos(line of sight to x), assuming the relative
    /// motion is longitudinal; `None` without radar points.
    pub range_rate_mps: Option<f32>,
    /// Number of candidate points in the cluster (≤ [`CANDIDATES`]).
    pub points: u32,
}

/// Result of the pass over all clouds of a tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PassResult {
    /// Points inside the front box.
    pub front_points: u32,
    /// Points inside the rear box.
    pub rear_points: u32,
    /// Points with a NaN/Inf coordinate (ignored).
    pub nonfinite_points: u32,
    /// All points seen this tick.
    pub total_points: u32,
    /// h_f = d_min + v·τ exactly as computed (the box's x extent up to rounding), metres.
    pub front_box_length_m: f32,
    /// h_r = d_min + v_r·τ, metres.
    pub rear_box_length_m: f32,
    /// The front box used.
    pub front_box: AxisBox,
    /// The rear box used.
    pub rear_box: AxisBox,
    /// Nearest front object in the corridor.
    pub front_nearest: Option<NearestObject>,
    /// Nearest rear object in the corridor.
    pub rear_nearest: Option<NearestObject>,
}

/// Per-tick accumulator: [`PointPass::begin`], then [`PointPass::add_cloud`] per
/// cloud, then [`PointPass::result`]. No allocation.
#[derive(Debug, Clone)]
pub struct PointPass {
    geometry: VehicleGeometry,
    zones: ZoneParams,
    corridor: CorridorParams,
    front_box: AxisBox,
    rear_box: AxisBox,
    front_len_m: f32,
    rear_len_m: f32,
    front_points: u32,
    rear_points: u32,
    nonfinite_points: u32,
    total_points: u32,
    front: Candidates,
    rear: Candidates,
    small_keys: SmallKeys,
}

/// Everything the hot loop needs, copied into locals. The boxes and corridors share
/// their z range and the bumper faces by construction ([`crate::zones`]), so those
/// comparisons are computed once per point. To save two adds per point, x and z are
/// compared in the sensor-origin-centred vehicle frame: [`Kernel::transform`] omits
/// the x/z translation and the x/z bounds are shifted by it instead (identical for
/// sensors mounted at x = z = 0; otherwise faces move by at most an f32 rounding).
#[derive(Clone, Copy)]
struct Kernel {
    r: [f32; 9],
    t: [f32; 3],
    /// Front bumper x: lower x face of the front box and the front corridor.
    front_x_m: f32,
    /// Upper x face of the front box (front bumper + h_f).
    front_box_hi_x_m: f32,
    /// Upper x end of the front corridor.
    front_corr_hi_x_m: f32,
    /// Rear bumper x: upper x face of the rear box and the rear corridor.
    rear_x_m: f32,
    /// Lower x face of the rear box (rear bumper − h_r).
    rear_box_lo_x_m: f32,
    /// Lower x end of the rear corridor.
    rear_corr_lo_x_m: f32,
    /// Box half width (|y| ≤).
    box_hw_m: f32,
    /// Corridor half width (|y| ≤).
    corr_hw_m: f32,
    /// Shared z range of boxes and corridors.
    z_lo_m: f32,
    z_hi_m: f32,
}

impl Kernel {
    #[inline(always)]
    /// Rotation plus y translation: (vehicle x − sensor x, vehicle y, vehicle z − sensor z).
    fn transform(&self, x: f32, y: f32, z: f32) -> (f32, f32, f32) {
        let r = &self.r;
        (
            r[0] * x + r[1] * y + r[2] * z,
            r[3] * x + r[4] * y + r[5] * z + self.t[1],
            r[6] * x + r[7] * y + r[8] * z,
        )
    }

    /// Lateral/vertical corridor mask (shared by both sides).
    #[inline(always)]
    fn in_corridor_yz(&self, vy: f32, vz: f32) -> bool {
        (vy.abs() <= self.corr_hw_m) & (vz >= self.z_lo_m) & (vz <= self.z_hi_m)
    }

    /// Range ahead of the front bumper, unmasked. `+ 0.0` makes a −0 (vx = −0 with the
    /// bumper at x = +0) +0, so the bits of every range in the corridor order like values.
    #[inline(always)]
    fn front_range_m(&self, vx: f32) -> f32 {
        (vx - self.front_x_m) + 0.0
    }

    /// Range behind the rear bumper, unmasked (signed zero as in [`Self::front_range_m`]).
    #[inline(always)]
    fn rear_range_m(&self, vx: f32) -> f32 {
        (self.rear_x_m - vx) + 0.0
    }

    #[inline(always)]
    fn front_range(&self, vx: f32, vy: f32, vz: f32) -> Option<f32> {
        let m =
            (vx >= self.front_x_m) & (vx <= self.front_corr_hi_x_m) & self.in_corridor_yz(vy, vz);
        m.then_some(self.front_range_m(vx))
    }

    #[inline(always)]
    fn rear_range(&self, vx: f32, vy: f32, vz: f32) -> Option<f32> {
        let m = (vx <= self.rear_x_m) & (vx >= self.rear_corr_lo_x_m) & self.in_corridor_yz(vy, vz);
        m.then_some(self.rear_range_m(vx))
    }
}

/// Box and non-finite counts of one cloud (or of part of one).
#[derive(Debug, Clone, Copy, Default)]
struct CloudCounts {
    front: u32,
    rear: u32,
    bad: u32,
}

impl CloudCounts {
    #[inline(always)]
    fn add(&mut self, o: CloudCounts) {
        self.front += o.front;
        self.rear += o.rear;
        self.bad += o.bad;
    }
}

/// What the hot loop computes for one point: box hits, non-finite flag and the
/// corridor keys (range bits, `u32::MAX` outside the corridor) for both sides.
/// NaN fails every comparison, so non-finite points are in no box and no corridor.
#[derive(Clone, Copy)]
struct PointHit {
    front: u32,
    rear: u32,
    bad: u32,
    front_key: u32,
    rear_key: u32,
}

#[inline(always)]
fn classify_point(k: &Kernel, x: f32, y: f32, z: f32) -> PointHit {
    let (vx, vy, vz) = k.transform(x, y, z);
    let finite = vx.is_finite() & vy.is_finite() & vz.is_finite();
    let z_in = (vz >= k.z_lo_m) & (vz <= k.z_hi_m);
    let ay = vy.abs();
    let box_yz = (ay <= k.box_hw_m) & z_in;
    let corr_yz = (ay <= k.corr_hw_m) & z_in;
    let ahead = vx >= k.front_x_m;
    let behind = vx <= k.rear_x_m;
    let fm = ahead & (vx <= k.front_corr_hi_x_m) & corr_yz;
    let rm = behind & (vx >= k.rear_corr_lo_x_m) & corr_yz;
    PointHit {
        front: (ahead & (vx <= k.front_box_hi_x_m) & box_yz) as u32,
        rear: (behind & (vx >= k.rear_box_lo_x_m) & box_yz) as u32,
        bad: (!finite) as u32,
        front_key: if fm {
            k.front_range_m(vx).to_bits()
        } else {
            u32::MAX
        },
        rear_key: if rm {
            k.rear_range_m(vx).to_bits()
        } else {
            u32::MAX
        },
    }
}

/// Counts and corridor minima of one sub-block.
#[derive(Debug, Clone, Copy)]
struct BlockScan {
    counts: CloudCounts,
    front_min: u32,
    rear_min: u32,
}

/// The hot loop over one sub-block (at most [`SUB`] points) in plain Rust: fused
/// transform, box counts, non-finite count and masked corridor minima as scalar
/// reductions (the loop vectoriser turns them into SIMD reductions; integer minima on
/// the range bits — ranges are ≥ +0, so bit patterns order like values — because f32
/// min reductions are not vectorised without fast-math). With `STORE` every point's
/// corridor keys are also written to `front_keys` / `rear_keys` (the small-cloud path).
#[inline(always)]
fn scan_block_scalar<const STORE: bool>(
    k: &Kernel,
    xs: &[f32],
    ys: &[f32],
    zs: &[f32],
    front_keys: &mut [u32],
    rear_keys: &mut [u32],
) -> BlockScan {
    let m = xs.len().min(ys.len()).min(zs.len());
    let (xs, ys, zs) = (&xs[..m], &ys[..m], &zs[..m]);
    // Without `STORE` the key slices may be empty; they are then never indexed.
    let (fk, rk) = if STORE {
        (&mut front_keys[..m], &mut rear_keys[..m])
    } else {
        (&mut [][..], &mut [][..])
    };
    let (mut front, mut rear, mut bad) = (0u32, 0u32, 0u32);
    let (mut fmin, mut rmin) = (u32::MAX, u32::MAX);
    for i in 0..m {
        let h = classify_point(k, xs[i], ys[i], zs[i]);
        front += h.front;
        rear += h.rear;
        bad += h.bad;
        fmin = fmin.min(h.front_key);
        rmin = rmin.min(h.rear_key);
        if STORE {
            fk[i] = h.front_key;
            rk[i] = h.rear_key;
        }
    }
    BlockScan {
        counts: CloudCounts { front, rear, bad },
        front_min: fmin,
        rear_min: rmin,
    }
}

/// The loop over a cloud's sub-blocks with a given block scanner: sums the counts, and
/// sub-blocks whose minimum beats `limits` (the candidate lists' thresholds) enter the
/// block lists for the re-scan.
#[inline(always)]
fn scan_blocks(
    xs: &[f32],
    ys: &[f32],
    zs: &[f32],
    limits: (u32, u32),
    blocks: (&mut BlockList, &mut BlockList),
    mut scan_block: impl FnMut(&[f32], &[f32], &[f32]) -> BlockScan,
) -> CloudCounts {
    let (front_limit, rear_limit) = limits;
    let (front_blocks, rear_blocks) = blocks;
    let mut c = CloudCounts::default();
    let sub_blocks = xs.chunks(SUB).zip(ys.chunks(SUB)).zip(zs.chunks(SUB));
    for (sb, ((bx, by), bz)) in sub_blocks.enumerate() {
        let s = scan_block(bx, by, bz);
        c.add(s.counts);
        if s.front_min < front_limit {
            front_blocks.insert(s.front_min, sb * SUB);
        }
        if s.rear_min < rear_limit {
            rear_blocks.insert(s.rear_min, sb * SUB);
        }
    }
    c
}

/// The baseline build of the cloud scan (any x86-64 / other targets).
fn scan_cloud_baseline(
    k: &Kernel,
    xs: &[f32],
    ys: &[f32],
    zs: &[f32],
    limits: (u32, u32),
    blocks: (&mut BlockList, &mut BlockList),
) -> CloudCounts {
    let k = *k;
    scan_blocks(xs, ys, zs, limits, blocks, |bx, by, bz| {
        scan_block_scalar::<false>(&k, bx, by, bz, &mut [], &mut [])
    })
}

/// Runtime-dispatched cloud scan: the AVX2 kernel ([`avx2`]) when the CPU has it,
/// else the baseline build. Both give identical results (tested).
fn scan_cloud(
    k: &Kernel,
    xs: &[f32],
    ys: &[f32],
    zs: &[f32],
    limits: (u32, u32),
    blocks: (&mut BlockList, &mut BlockList),
) -> CloudCounts {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: AVX2 support was just detected.
            return unsafe { avx2::scan_cloud(k, xs, ys, zs, limits, blocks) };
        }
    }
    scan_cloud_baseline(k, xs, ys, zs, limits, blocks)
}

/// Corridor keys of a small cloud (at most one sub-block), one per point: scratch
/// kept in [`PointPass`], written before it is read.
#[derive(Debug, Clone)]
struct SmallKeys {
    front: [u32; SUB],
    rear: [u32; SUB],
}

/// The baseline build of the small-cloud scan.
fn scan_small_baseline(
    k: &Kernel,
    xs: &[f32],
    ys: &[f32],
    zs: &[f32],
    keys: &mut SmallKeys,
) -> CloudCounts {
    scan_block_scalar::<true>(k, xs, ys, zs, &mut keys.front, &mut keys.rear).counts
}

/// Runtime-dispatched scan of a cloud of at most [`SUB`] points (radar): the same
/// per-point work as [`scan_cloud`], but every point's corridor keys are stored, so
/// the candidates are collected from the keys instead of by a second, transforming pass.
fn scan_small(k: &Kernel, xs: &[f32], ys: &[f32], zs: &[f32], keys: &mut SmallKeys) -> CloudCounts {
    debug_assert!(xs.len() <= SUB);
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: AVX2 support was just detected.
            return unsafe { avx2::scan_small(k, xs, ys, zs, keys) };
        }
    }
    scan_small_baseline(k, xs, ys, zs, keys)
}

/// Bits of a non-negative threshold (∞ → `u32::MAX`-like ordering preserved).
#[inline]
fn threshold_bits(t: f32) -> u32 {
    t.to_bits()
}

impl PointPass {
    /// Creates the accumulator (call [`PointPass::begin`] before each tick).
    pub fn new(geometry: VehicleGeometry, zones: ZoneParams, corridor: CorridorParams) -> Self {
        Self {
            front_box: front_box(&geometry, &zones, 0.0),
            rear_box: rear_box(&geometry, &zones, 0.0),
            front_len_m: zones.headway_m(0.0),
            rear_len_m: zones.headway_m(0.0),
            geometry,
            zones,
            corridor,
            front_points: 0,
            rear_points: 0,
            nonfinite_points: 0,
            total_points: 0,
            front: Candidates::new(),
            rear: Candidates::new(),
            small_keys: SmallKeys {
                front: [u32::MAX; SUB],
                rear: [u32::MAX; SUB],
            },
        }
    }

    /// Vehicle geometry in use.
    pub fn geometry(&self) -> &VehicleGeometry {
        &self.geometry
    }

    /// Zone parameters in use.
    pub fn zones(&self) -> &ZoneParams {
        &self.zones
    }

    /// Corridor parameters in use.
    pub fn corridor(&self) -> &CorridorParams {
        &self.corridor
    }

    /// Starts a tick: sets the box lengths from the ego speed and the rear vehicle's
    /// absolute speed (0 when none is tracked) and clears the counters.
    pub fn begin(&mut self, ego_speed_mps: f32, rear_vehicle_speed_mps: f32) {
        self.front_box = front_box(&self.geometry, &self.zones, ego_speed_mps);
        self.rear_box = rear_box(&self.geometry, &self.zones, rear_vehicle_speed_mps);
        self.front_len_m = self.zones.headway_m(ego_speed_mps);
        self.rear_len_m = self.zones.headway_m(rear_vehicle_speed_mps);
        self.front_points = 0;
        self.rear_points = 0;
        self.nonfinite_points = 0;
        self.total_points = 0;
        self.front.clear();
        self.rear.clear();
    }

    fn kernel(&self, cloud: &CloudView<'_>) -> Kernel {
        let m: Matrix3<f32> = cloud
            .vehicle_from_sensor
            .rotation
            .to_rotation_matrix()
            .into_inner();
        let t: Vector3<f32> = cloud.vehicle_from_sensor.translation.vector;
        let g = &self.geometry;
        let c = &self.corridor;
        Kernel {
            r: [
                m[(0, 0)],
                m[(0, 1)],
                m[(0, 2)],
                m[(1, 0)],
                m[(1, 1)],
                m[(1, 2)],
                m[(2, 0)],
                m[(2, 1)],
                m[(2, 2)],
            ],
            t: [t.x, t.y, t.z],
            front_x_m: g.front_bumper_x_m - t.x,
            front_box_hi_x_m: self.front_box.max_x_m - t.x,
            front_corr_hi_x_m: g.front_bumper_x_m + c.max_range_m - t.x,
            rear_x_m: g.rear_bumper_x_m - t.x,
            rear_box_lo_x_m: self.rear_box.min_x_m - t.x,
            rear_corr_lo_x_m: g.rear_bumper_x_m - c.max_range_m - t.x,
            box_hw_m: self.front_box.max_y_m,
            corr_hw_m: c.half_width_m,
            z_lo_m: self.front_box.min_z_m - t.z,
            z_hi_m: self.front_box.max_z_m - t.z,
        }
    }

    /// Adds one cloud's points to this tick's counts and candidates.
    pub fn add_cloud(&mut self, cloud: &CloudView<'_>) -> Result<(), CloudError> {
        self.add_cloud_via(cloud, cloud.len() <= SUB)
    }

    /// [`PointPass::add_cloud`] by the small-cloud path (at most [`SUB`] points) or the
    /// sub-block path; both give the same result (tested).
    fn add_cloud_via(&mut self, cloud: &CloudView<'_>, small: bool) -> Result<(), CloudError> {
        cloud.validate()?;
        let k = self.kernel(cloud);
        let n = cloud.len();
        self.total_points = self.total_points.saturating_add(n as u32);
        let doppler = if cloud.sensor_kind == SensorKind::Radar && !cloud.radial_velocity.is_empty()
        {
            Some(cloud.radial_velocity)
        } else {
            None
        };
        if small && n <= SUB {
            self.add_small_cloud(&k, cloud, doppler);
            return Ok(());
        }
        let mut front_blocks = BlockList::new();
        let mut rear_blocks = BlockList::new();
        let limits = (
            threshold_bits(self.front.threshold_m()),
            threshold_bits(self.rear.threshold_m()),
        );
        let c = scan_cloud(
            &k,
            cloud.x,
            cloud.y,
            cloud.z,
            limits,
            (&mut front_blocks, &mut rear_blocks),
        );
        self.add_counts(c);
        // Re-scan only the blocks that can hold one of the nearest points, nearest
        // first; stop once a block's minimum cannot beat the candidate list.
        for &(bits, s0) in &front_blocks.items[..front_blocks.len] {
            if bits >= threshold_bits(self.front.threshold_m()) {
                break;
            }
            self.rescan(&k, cloud, doppler, s0, (s0 + SUB).min(n), true, false);
        }
        for &(bits, s0) in &rear_blocks.items[..rear_blocks.len] {
            if bits >= threshold_bits(self.rear.threshold_m()) {
                break;
            }
            self.rescan(&k, cloud, doppler, s0, (s0 + SUB).min(n), false, true);
        }
        Ok(())
    }

    fn add_counts(&mut self, c: CloudCounts) {
        self.front_points += c.front;
        self.rear_points += c.rear;
        self.nonfinite_points += c.bad;
    }

    /// A cloud of at most one sub-block: one vector pass that keeps every point's
    /// corridor keys, then the candidates straight from the keys, in point order (the
    /// order the re-scan of that one block would insert them in). The ranges are the
    /// key bits, computed by the same f32 operations as the re-scan's.
    fn add_small_cloud(&mut self, k: &Kernel, cloud: &CloudView<'_>, doppler: Option<&[f32]>) {
        let c = scan_small(k, cloud.x, cloud.y, cloud.z, &mut self.small_keys);
        self.add_counts(c);
        // The thresholds only change when a candidate is inserted.
        let mut front_limit = threshold_bits(self.front.threshold_m());
        let mut rear_limit = threshold_bits(self.rear.threshold_m());
        for i in 0..cloud.len() {
            let (fk, rk) = (self.small_keys.front[i], self.small_keys.rear[i]);
            if fk < front_limit || rk < rear_limit {
                let front = (fk < front_limit).then(|| f32::from_bits(fk));
                let rear = (rk < rear_limit).then(|| f32::from_bits(rk));
                self.insert_point(k, cloud, doppler, i, front, rear);
                front_limit = threshold_bits(self.front.threshold_m());
                rear_limit = threshold_bits(self.rear.threshold_m());
            }
        }
    }

    /// Scalar re-scan of one sub-block to collect corridor candidates (≤ 2·K blocks per cloud).
    #[allow(clippy::too_many_arguments)]
    fn rescan(
        &mut self,
        k: &Kernel,
        cloud: &CloudView<'_>,
        doppler: Option<&[f32]>,
        start: usize,
        end: usize,
        want_front: bool,
        want_rear: bool,
    ) {
        for i in start..end {
            let (vx, vy, vz) = k.transform(cloud.x[i], cloud.y[i], cloud.z[i]);
            let front = k
                .front_range(vx, vy, vz)
                .filter(|&r| want_front && r < self.front.threshold_m());
            let rear = k
                .rear_range(vx, vy, vz)
                .filter(|&r| want_rear && r < self.rear.threshold_m());
            if front.is_some() || rear.is_some() {
                self.insert_point(k, cloud, doppler, i, front, rear);
            }
        }
    }

    /// Inserts point `i` as a front and/or rear candidate at the given ranges, with
    /// its doppler range rate.
    fn insert_point(
        &mut self,
        k: &Kernel,
        cloud: &CloudView<'_>,
        doppler: Option<&[f32]>,
        i: usize,
        front: Option<f32>,
        rear: Option<f32>,
    ) {
        let radar = cloud.sensor_kind == SensorKind::Radar;
        // Longitudinal rate of the point's x from the doppler:
        // v_radial = cos(los, x) · d(vx)/dt.
        let dxdt = match doppler {
            Some(d) => {
                let (x, y, z) = (cloud.x[i], cloud.y[i], cloud.z[i]);
                let vx = k.transform(x, y, z).0;
                let norm = (x * x + y * y + z * z).sqrt();
                let cos = if norm > 0.0 { vx / norm } else { 0.0 };
                if cos.abs() >= MIN_LOS_COS && d[i].is_finite() {
                    d[i] / cos
                } else {
                    f32::NAN
                }
            }
            None => f32::NAN,
        };
        if let Some(r) = front {
            // Front range = vx − bumper: d range/dt = d(vx)/dt.
            self.front.insert(Candidate {
                range_m: r,
                rate_mps: dxdt,
                radar,
            });
        }
        if let Some(r) = rear {
            // Rear range = bumper − vx: d range/dt = −d(vx)/dt.
            self.rear.insert(Candidate {
                range_m: r,
                rate_mps: -dxdt,
                radar,
            });
        }
    }

    /// This tick's counts, boxes and nearest objects so far.
    pub fn result(&self) -> PassResult {
        let c = &self.corridor;
        PassResult {
            front_points: self.front_points,
            rear_points: self.rear_points,
            nonfinite_points: self.nonfinite_points,
            total_points: self.total_points,
            front_box_length_m: self.front_len_m,
            rear_box_length_m: self.rear_len_m,
            front_box: self.front_box,
            rear_box: self.rear_box,
            front_nearest: self.front.select(c),
            rear_nearest: self.rear.select(c),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    use crate::geometry::TEST_CAR;
    use nalgebra::Isometry3;

    fn pass() -> PointPass {
        PointPass::new(TEST_CAR, ZoneParams::default(), CorridorParams::default())
    }

    fn run(p: &mut PointPass, kind: SensorKind, pts: &[(f32, f32, f32)], rv: &[f32]) -> PassResult {
        let iso = Isometry3::identity();
        let x: Vec<f32> = pts.iter().map(|p| p.0).collect();
        let y: Vec<f32> = pts.iter().map(|p| p.1).collect();
        let z: Vec<f32> = pts.iter().map(|p| p.2).collect();
        p.add_cloud(&CloudView::new(kind, &iso, &x, &y, &z, rv).unwrap())
            .unwrap();
        p.result()
    }

    #[test]
    fn counts_boxes_and_nonfinite() {
        let mut p = pass();
        p.begin(20.0, 0.0); // front box x ∈ [3.7, 67.7], rear x ∈ [-5, -1]
        let r = run(
            &mut p,
            SensorKind::Lidar,
            &[
                (10.0, 0.0, 1.0),
                (67.7, 0.0, 1.0),
                (67.8, 0.0, 1.0),
                (10.0, 0.0, 0.1), // ground
                (-3.0, 0.5, 1.0),
                (f32::NAN, 0.0, 1.0),
                (1.0, f32::INFINITY, 1.0),
                (0.0, 0.0, 0.0), // inside the car footprint: neither box
            ],
            &[],
        );
        assert_eq!(r.front_points, 2);
        assert_eq!(r.rear_points, 1);
        assert_eq!(r.nonfinite_points, 2);
        assert_eq!(r.total_points, 8);
    }

    #[test]
    fn single_outlier_is_skipped() {
        let mut p = pass();
        p.begin(10.0, 0.0);
        let r = run(
            &mut p,
            SensorKind::Lidar,
            &[
                (8.0, 0.0, 1.0),
                (33.7, 0.2, 1.0),
                (33.9, -0.3, 1.2),
                (34.0, 0.0, 0.9),
            ],
            &[],
        );
        let n = r.front_nearest.unwrap();
        assert!((n.range_m - 30.0).abs() < 1e-4, "{n:?}");
        assert_eq!(n.points, 3);
        assert_eq!(n.range_rate_mps, None);
        assert!(r.rear_nearest.is_none());
    }

    #[test]
    fn lone_point_is_no_object_unless_filter_disabled() {
        let mut p = pass();
        p.begin(10.0, 0.0);
        let r = run(&mut p, SensorKind::Lidar, &[(20.0, 0.0, 1.0)], &[]);
        assert!(r.front_nearest.is_none());
        let c = CorridorParams {
            min_cluster_points: 1,
            ..Default::default()
        };
        let mut p = PointPass::new(TEST_CAR, ZoneParams::default(), c);
        p.begin(10.0, 0.0);
        let r = run(&mut p, SensorKind::Lidar, &[(20.0, 0.0, 1.0)], &[]);
        assert!((r.front_nearest.unwrap().range_m - 16.3).abs() < 1e-4);
    }

    #[test]
    fn a_lone_radar_detection_is_an_object_by_default() {
        // A car 50 m ahead seen by radar as one detection with its doppler.
        let mut p = pass();
        p.begin(10.0, 0.0);
        let r = run(&mut p, SensorKind::Radar, &[(50.0, 0.0, 0.5)], &[-10.0]);
        let n = r.front_nearest.expect("one radar detection is an object");
        assert!((n.range_m - 46.3).abs() < 1e-4, "{n:?}");
        assert_eq!(n.points, 1);
        assert!((n.range_rate_mps.unwrap() + 10.0).abs() < 1e-3);
        // A lone LIDAR return nearer than it is still an outlier, the radar car is kept.
        let mut p = pass();
        p.begin(10.0, 0.0);
        run(&mut p, SensorKind::Lidar, &[(20.0, 0.0, 1.0)], &[]);
        let r = run(&mut p, SensorKind::Radar, &[(50.0, 0.0, 0.5)], &[-10.0]);
        assert!((r.front_nearest.unwrap().range_m - 46.3).abs() < 1e-4);
        // Radar that reports several detections per car can ask for two.
        let c = CorridorParams {
            radar_min_cluster_points: 2,
            ..Default::default()
        };
        let mut p = PointPass::new(TEST_CAR, ZoneParams::default(), c);
        p.begin(10.0, 0.0);
        let r = run(&mut p, SensorKind::Radar, &[(50.0, 0.0, 0.5)], &[-10.0]);
        assert!(r.front_nearest.is_none());
        let r = run(&mut p, SensorKind::Radar, &[(50.4, 0.1, 0.6)], &[-10.0]);
        assert_eq!(r.front_nearest.unwrap().points, 2);
    }

    #[test]
    fn outside_corridor_or_too_high_is_ignored() {
        let mut p = pass();
        p.begin(10.0, 0.0);
        let r = run(
            &mut p,
            SensorKind::Lidar,
            &[
                (20.0, 2.0, 1.0),
                (20.0, 2.0, 1.0),
                (20.0, 0.0, 5.0),
                (20.0, 0.0, 5.0),
            ],
            &[],
        );
        assert!(r.front_nearest.is_none());
    }

    #[test]
    fn radar_doppler_gives_range_rate_front_and_rear() {
        let mut p = pass();
        p.begin(10.0, 0.0);
        // Front: two detections closing at 5 m/s, on axis.
        // Rear: radar at the origin also sees two points behind, doppler −3 (approaching)
        // → rear vehicle range shrinking: rate −3.
        let r = run(
            &mut p,
            SensorKind::Radar,
            &[
                (25.0, 0.0, 1.0),
                (25.5, 0.0, 1.0),
                (-11.0, 0.0, 1.0),
                (-11.2, 0.0, 1.0),
            ],
            &[-5.0, -5.0, -3.0, -3.0],
        );
        let f = r.front_nearest.unwrap();
        assert!((f.range_m - 21.3).abs() < 1e-4);
        // The points are slightly above the sensor, so cos < 1 and |rate| ≥ 5.
        let rate = f.range_rate_mps.unwrap();
        assert!(rate < -5.0 && rate > -5.01, "{rate}");
        let b = r.rear_nearest.unwrap();
        assert!((b.range_m - 10.0).abs() < 1e-4);
        let rate = b.range_rate_mps.unwrap();
        assert!(rate < -3.0 && rate > -3.03, "{rate}");
    }

    #[test]
    fn candidates_merge_across_clouds_and_chunks() {
        let mut p = pass();
        p.begin(10.0, 0.0);
        // 1000 far points, then (in a later chunk and a second cloud) a near pair.
        let far: Vec<(f32, f32, f32)> = (0..1000)
            .map(|i| (60.0 + i as f32 * 0.01, 0.0, 1.0))
            .collect();
        run(&mut p, SensorKind::Lidar, &far, &[]);
        assert!((p.result().front_nearest.unwrap().range_m - 56.3).abs() < 1e-3);
        let r = run(
            &mut p,
            SensorKind::Lidar,
            &[(15.0, 0.0, 1.0), (15.2, 0.0, 1.0)],
            &[],
        );
        assert!((r.front_nearest.unwrap().range_m - 11.3).abs() < 1e-4);
        assert_eq!(r.total_points, 1002);
    }

    /// The dispatched scan (AVX2 on most x86-64 machines) and the baseline build give
    /// identical counts and block lists; returns the counts and the front list's length.
    fn assert_scans_agree(k: &Kernel, x: &[f32], y: &[f32], z: &[f32]) -> (CloudCounts, usize) {
        let (mut fa, mut ra, mut fb, mut rb) = (
            BlockList::new(),
            BlockList::new(),
            BlockList::new(),
            BlockList::new(),
        );
        let lim = (u32::MAX, u32::MAX);
        let a = scan_cloud(k, x, y, z, lim, (&mut fa, &mut ra));
        let b = scan_cloud_baseline(k, x, y, z, lim, (&mut fb, &mut rb));
        assert_eq!((a.front, a.rear, a.bad), (b.front, b.rear, b.bad));
        assert_eq!((fa.items, fa.len), (fb.items, fb.len));
        assert_eq!((ra.items, ra.len), (rb.items, rb.len));
        (a, fa.len)
    }

    #[test]
    fn baseline_and_dispatched_scans_agree() {
        // The dispatched scan (AVX2 on most x86-64 machines) and the baseline build of
        // the same loop must give identical counts and block lists.
        let mut p = pass();
        p.begin(25.0, 12.0);
        let iso = crate::geometry::Extrinsics {
            x_m: 1.2,
            z_m: 1.7,
            pitch_rad: 0.05,
            yaw_rad: 0.3,
            ..Default::default()
        }
        .vehicle_from_sensor();
        let n = 5000;
        let f = |i: usize, a: f32| ((i as f32 * a).sin() * 43758.547).fract();
        let x: Vec<f32> = (0..n)
            .map(|i| -80.0 + 200.0 * f(i, 12.9898).abs())
            .collect();
        let mut y: Vec<f32> = (0..n).map(|i| 4.0 * f(i, 78.233)).collect();
        let z: Vec<f32> = (0..n).map(|i| -2.0 + 2.0 * f(i, 39.425).abs()).collect();
        y[17] = f32::NAN;
        y[4000] = f32::INFINITY;
        let c = CloudView::new(SensorKind::Lidar, &iso, &x, &y, &z, &[]).unwrap();
        let k = p.kernel(&c);
        let (a, front_blocks) = assert_scans_agree(&k, &x, &y, &z);
        assert_eq!(a.bad, 2);
        assert!(a.front > 0 && a.rear > 0, "{a:?}");
        assert_eq!(front_blocks, CANDIDATES);
        // The small-cloud scan, every length up to one sub-block (tails of 0–7 points
        // after the 8-point steps), keys point by point.
        for n in 0..=SUB {
            let (xs, ys, zs) = (&x[..n], &y[16..16 + n], &z[..n]);
            let (mut ka, mut kb) = (
                SmallKeys {
                    front: [0; SUB],
                    rear: [0; SUB],
                },
                SmallKeys {
                    front: [1; SUB],
                    rear: [1; SUB],
                },
            );
            let a = scan_small(&k, xs, ys, zs, &mut ka);
            let b = scan_small_baseline(&k, xs, ys, zs, &mut kb);
            assert_eq!(
                (a.front, a.rear, a.bad),
                (b.front, b.rear, b.bad),
                "n = {n}"
            );
            assert_eq!(ka.front[..n], kb.front[..n], "n = {n}");
            assert_eq!(ka.rear[..n], kb.rear[..n], "n = {n}");
        }
    }

    #[test]
    fn dispatched_scan_agrees_on_faces_and_non_finite_values() {
        // Points exactly on every face, just inside and outside, and NaN / ±∞ in each
        // coordinate: the AVX2 comparisons must treat them as the scalar ones do.
        let mut p = pass();
        p.begin(20.0, 10.0);
        let iso = nalgebra::Isometry3::identity();
        let probe = CloudView::new(SensorKind::Lidar, &iso, &[0.0], &[0.0], &[0.0], &[]).unwrap();
        let k = p.kernel(&probe);
        let xs_faces = [
            k.front_x_m,
            k.front_box_hi_x_m,
            k.front_corr_hi_x_m,
            k.rear_x_m,
            k.rear_box_lo_x_m,
            k.rear_corr_lo_x_m,
            10.0,
            -3.0,
        ];
        let ys_faces = [0.0, k.box_hw_m, -k.box_hw_m, k.corr_hw_m, -k.corr_hw_m];
        let zs_faces = [k.z_lo_m, k.z_hi_m, 1.0];
        let odd = [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, -0.0];
        let (mut x, mut y, mut z) = (Vec::new(), Vec::new(), Vec::new());
        for &fx in &xs_faces {
            for dx in [-1e-3f32, 0.0, 1e-3] {
                for &fy in &ys_faces {
                    for &fz in &zs_faces {
                        x.push(fx + dx);
                        y.push(fy);
                        z.push(fz);
                    }
                }
            }
        }
        for &v in &odd {
            for c in 0..3 {
                let mut q = [10.0f32, 0.0, 1.0];
                q[c] = v;
                x.push(q[0]);
                y.push(q[1]);
                z.push(q[2]);
            }
        }
        let (a, _) = assert_scans_agree(&k, &x, &y, &z);
        assert!(a.front > 0 && a.rear > 0 && a.bad == 9, "{a:?}");
        // The small-cloud scans (keys stored) on the same points, a sub-block at a time.
        for ((xs, ys), zs) in x.chunks(SUB).zip(y.chunks(SUB)).zip(z.chunks(SUB)) {
            let mut ka = SmallKeys {
                front: [0; SUB],
                rear: [0; SUB],
            };
            let mut kb = ka.clone();
            let a = scan_small(&k, xs, ys, zs, &mut ka);
            let b = scan_small_baseline(&k, xs, ys, zs, &mut kb);
            let n = xs.len();
            assert_eq!((a.front, a.rear, a.bad), (b.front, b.rear, b.bad));
            assert_eq!(ka.front[..n], kb.front[..n]);
            assert_eq!(ka.rear[..n], kb.rear[..n]);
        }
    }

    #[test]
    fn a_negative_zero_range_is_a_candidate_on_every_path() {
        // A sensor at the front bumper's x (so the bumper is at x = +0 in the loop's
        // frame) and a point whose transformed x is −0: its range is 0, not −0, on the
        // small-cloud path (AVX2 and baseline keys) and the sub-block path alike.
        let g = TEST_CAR;
        let iso = nalgebra::Isometry3::translation(g.front_bumper_x_m, 0.0, 1.5);
        // (−0·1 + (−1)·0) + (−1)·0 = −0.
        let (x, y, z) = ([-0.0f32], [-1.0f32], [-1.0f32]);
        let cloud = CloudView::new(SensorKind::Radar, &iso, &x, &y, &z, &[]).unwrap();
        let k = pass().kernel(&cloud);
        assert_eq!(k.front_x_m.to_bits(), 0.0f32.to_bits());
        assert_eq!(
            k.transform(x[0], y[0], z[0]).0.to_bits(),
            (-0.0f32).to_bits()
        );
        let mut results = Vec::new();
        for small in [true, false] {
            let mut p = pass();
            p.begin(10.0, 0.0);
            p.add_cloud_via(&cloud, small).unwrap();
            results.push(p.result());
        }
        assert_eq!(results[0], results[1]);
        let nearest = results[0]
            .front_nearest
            .expect("the point is a radar object");
        assert_eq!(nearest.range_m.to_bits(), 0.0f32.to_bits());
        let mut keys = SmallKeys {
            front: [1; SUB],
            rear: [1; SUB],
        };
        scan_small_baseline(&k, &x, &y, &z, &mut keys);
        assert_eq!(keys.front[0], 0);
        scan_small(&k, &x, &y, &z, &mut keys);
        assert_eq!(keys.front[0], 0);
    }

    #[test]
    fn small_cloud_path_equals_sub_block_path() {
        // Clouds of up to one sub-block take the key-buffer path; it must give exactly
        // what the sub-block scan and re-scan give, across clouds of one tick (radar with
        // doppler, ties, non-finite points, candidates carried over from a first cloud).
        let iso = crate::geometry::Extrinsics {
            x_m: 3.6,
            z_m: 0.5,
            yaw_rad: 0.02,
            ..Default::default()
        }
        .vehicle_from_sensor();
        let f = |i: usize, a: f32| ((i as f32 * a).sin() * 43758.547).fract();
        for n in [0usize, 1, 7, 64, 127, SUB] {
            let x: Vec<f32> = (0..n)
                .map(|i| -90.0 + 200.0 * f(i, 12.9898).abs())
                .collect();
            let mut y: Vec<f32> = (0..n).map(|i| 3.0 * f(i, 78.233)).collect();
            let z: Vec<f32> = (0..n).map(|i| 1.0 * f(i, 39.425).abs()).collect();
            let v: Vec<f32> = (0..n).map(|i| 10.0 * f(i, 3.17)).collect();
            let mut x = x;
            if n > 5 {
                y[3] = f32::NAN;
                // Points 4 and 5: the same place ahead (a tie among the nearest
                // candidates, kept in point order), different doppler.
                (x[4], y[4], x[5], y[5]) = (5.0, 0.0, 5.0, 0.0);
            }
            let cloud = CloudView::new(SensorKind::Radar, &iso, &x, &y, &z, &v).unwrap();
            let first = CloudView::new(SensorKind::Lidar, &iso, &x, &z, &y, &[]).unwrap();
            let (mut a, mut b) = (pass(), pass());
            for p in [&mut a, &mut b] {
                p.begin(22.0, 9.0);
                p.add_cloud_via(&first, false).unwrap();
            }
            a.add_cloud_via(&cloud, true).unwrap();
            b.add_cloud_via(&cloud, false).unwrap();
            assert_eq!(a.result(), b.result(), "n = {n}");
            // Bit patterns: a lidar candidate's rate is NaN.
            let bits = |c: &Candidates| -> Vec<(u32, u32, bool)> {
                c.items[..c.len]
                    .iter()
                    .map(|c| (c.range_m.to_bits(), c.rate_mps.to_bits(), c.radar))
                    .collect()
            };
            assert_eq!(bits(&a.front), bits(&b.front), "n = {n}");
            assert_eq!(bits(&a.rear), bits(&b.rear), "n = {n}");
            if n >= 64 {
                assert!(
                    a.front.len > 0 && a.rear.len > 0,
                    "n = {n}: the test must see candidates"
                );
            }
        }
    }

    #[test]
    fn candidate_list_stays_sorted() {
        let mut c = Candidates::new();
        for r in [5.0, 3.0, 9.0, 1.0, 7.0, 2.0, 8.0, 4.0, 6.0, 0.5, 10.0] {
            c.insert(Candidate {
                range_m: r,
                rate_mps: f32::NAN,
                radar: false,
            });
        }
        let got: Vec<f32> = c.items[..c.len].iter().map(|c| c.range_m).collect();
        assert_eq!(got, vec![0.5, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]);
    }
}
