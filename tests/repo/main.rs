//! The repository as a newcomer and a deployer meet it: the layering of ARCHITECTURE.md (`architecture`), a
//! newcomer's first hour (`newcomer`), the systemd units (`deploy_systemd`), and the Slurm and Kubernetes
//! campaign submission (`slurm`). One binary (its modules run concurrently, two at a time): the tests that run a
//! real-time pair hold `turret_tests::rt_lock()`, and so does the Slurm bring-up, which keeps both cores busy
//! for a minute and would otherwise run beside a pair.

mod architecture;
mod deploy_systemd;
mod newcomer;
mod slurm;
