//! The search: `felis tune`'s space files, objective and driver (`tune`), CMA-ES
//! (`cmaes`), and the Slurm executor of searches and sweeps (`slurm`). It never imports
//! the live server.
pub mod cmaes;
pub mod slurm;
pub mod tune;
