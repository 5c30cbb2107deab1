//! What the sensors see: axis-aligned vehicle boxes in the ego vehicle frame, with their
//! velocity relative to the ego.

/// One vehicle body in the ego vehicle frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SceneBox {
    /// Minimum corner (x, y, z in m, ego vehicle frame).
    pub min: [f32; 3],
    /// Maximum corner (x, y, z in m, ego vehicle frame).
    pub max: [f32; 3],
    /// Velocity relative to the ego along the ego's x axis (m/s).
    pub rel_velocity_x_mps: f32,
    /// The ego's own body: rays that hit it give no return (self-filtered).
    pub is_ego: bool,
}

impl SceneBox {
    /// Slab test: the entry distance along `o + t d` (t ≥ 0) or `None`. `inv_d` = 1/d per axis.
    #[inline]
    pub fn ray_entry(&self, o: [f32; 3], inv_d: [f32; 3]) -> Option<f32> {
        let mut t0 = 0.0f32;
        let mut t1 = f32::INFINITY;
        for a in 0..3 {
            let ta = (self.min[a] - o[a]) * inv_d[a];
            let tb = (self.max[a] - o[a]) * inv_d[a];
            let (lo, hi) = if ta < tb { (ta, tb) } else { (tb, ta) };
            // NaN (0 * inf when the origin lies on a slab plane) must not widen the interval.
            if lo > t0 {
                t0 = lo;
            }
            if hi < t1 {
                t1 = hi;
            }
        }
        if t0 <= t1 {
            Some(t0)
        } else {
            None
        }
    }
}

/// All boxes plus the ego's speed (for stationary clutter doppler).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Scene {
    /// Every vehicle body, the ego's first.
    pub boxes: Vec<SceneBox>,
    /// The ego's speed (m/s).
    pub ego_speed_mps: f32,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn slab_hits_and_misses() {
        let b = SceneBox {
            min: [10.0, -1.0, 0.0],
            max: [14.0, 1.0, 1.5],
            rel_velocity_x_mps: 0.0,
            is_ego: false,
        };
        let inv = |d: [f32; 3]| [1.0 / d[0], 1.0 / d[1], 1.0 / d[2]];
        assert_eq!(
            b.ray_entry([0.0, 0.0, 1.0], inv([1.0, 0.0, 0.0])),
            Some(10.0)
        );
        assert_eq!(b.ray_entry([0.0, 0.0, 1.0], inv([-1.0, 0.0, 0.0])), None);
        assert_eq!(b.ray_entry([0.0, 0.0, 2.0], inv([1.0, 0.0, 0.0])), None);
        assert_eq!(b.ray_entry([0.0, 3.0, 1.0], inv([1.0, 0.0, 0.0])), None);
    }
}
