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
mod tests;
