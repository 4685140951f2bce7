//! What rays hit: the [`shape::Shape`] interface and its hit record, the analytic sphere
//! ([`sphere`]), and triangle meshes ([`mesh`]: the gate, files, generators and the BVH).

pub mod mesh;
pub mod shape;
pub mod sphere;
