//! Vehicle body geometry and sensor extrinsics: the shared `gvf_core` types (vehicle frame =
//! REP-103 base_link: origin on the ground below the rear-axle centre, x forward, y left, z up),
//! plus the simulator's default ego car.

pub use gvf_core::geometry::{Extrinsics, VehicleGeometry};

/// The simulator's ego car: `gvf_core`'s [`PASSENGER_CAR`](gvf_core::geometry::PASSENGER_CAR)
/// (4.8 × 1.85 × 1.5 m, front bumper 3.85 m ahead of the rear axle, rear bumper 0.95 m behind
/// it), which is also the daemon's default car.
pub const EGO_GEOMETRY: VehicleGeometry = gvf_core::geometry::PASSENGER_CAR;

/// A car of `length_m` with the rear axle 20 % of its length ahead of the rear bumper.
pub fn car(length_m: f64, width_m: f64, height_m: f64) -> VehicleGeometry {
    let rear = -0.2 * length_m;
    VehicleGeometry {
        length_m: length_m as f32,
        width_m: width_m as f32,
        height_m: height_m as f32,
        front_bumper_x_m: (length_m + rear) as f32,
        rear_bumper_x_m: rear as f32,
    }
}

/// Front bumper x (m) in the vehicle frame, as f64 for the physics.
pub fn front_x_m(g: &VehicleGeometry) -> f64 {
    g.front_bumper_x_m as f64
}

/// Rear bumper x (m, negative) in the vehicle frame, as f64 for the physics.
pub fn rear_x_m(g: &VehicleGeometry) -> f64 {
    g.rear_bumper_x_m as f64
}
