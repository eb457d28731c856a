//! thermosph: MPI-parallel number-density SPH for thermally driven flow.
//!
//! Layers: `case` (what the file says) -> `params` (what follows from it) -> `setup` (particles)
//! -> `pipeline` (the physics stages the case calls for, from `physics`) driven by `solver`
//! (kick-drift-kick) over a `domain` (MPI strips and halos), with `output` (parallel HDF5) and
//! `driver` (the run command). `walls` (the box's sides and wall groups) sits below both
//! `params` and `physics`; `physics` depends on nothing above it.
#![warn(missing_docs)]

pub mod benchmark;
pub mod case;
pub mod check;
pub mod domain;
pub mod driver;
pub mod exact_sum;
pub mod guards;
pub mod init_from;
pub mod kernel;
pub mod keys;
pub mod math;
pub mod memory;
pub mod neighbours;
pub mod output;
pub mod params;
pub mod particles;
pub mod periodic;
pub mod physics;
pub mod pipeline;
pub mod procfs;
pub mod progress;
pub mod restart;
pub mod setup;
pub mod simd;
pub mod solver;
pub mod stop;
pub mod summary;
#[doc(hidden)]
pub mod testing;
pub mod walls;
