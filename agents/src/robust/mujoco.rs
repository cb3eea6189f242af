//! MuJoCo as one of robust scoring's engines (`[ga.robust] engines = [..., "mujoco"]`).
//!
//! The CPG has no sensory feedback, so a genome's joint goals are the same whatever
//! engine carries the robot. They are recorded from the tree with the torso held
//! ([`corpus::goals_in`]) and replayed open-loop in MuJoCo by `bench/corpus_mujoco.py`,
//! the replay the gait corpus uses, with the contact options the fidelity suite chose.
//! The script sums the episode as our environment does ([`EpisodeSummary`]), and the
//! run's own fitness function scores it, so a MuJoCo score and a tree score are the same
//! measure of two engines' episodes.

use crate::evaluate::WorldEvaluator;
use crate::ga::Evaluation;
use anyhow::{anyhow, Context, Result};
use cpggym_env::env::{EpisodeSummary, EpisodeWorld};
use cpggym_env::fidelity::corpus::{self, Gait, Goals, Outcome};
use cpggym_env::{Env, EnvConfig, Mode};
use rayon::prelude::*;
use std::path::PathBuf;

/// Scores genomes in MuJoCo.
pub struct Mujoco {
    cfg: EnvConfig,
    python: PathBuf,
    processes: usize,
    len: usize,
    pool: rayon::ThreadPool,
}

/// One genome's episode in MuJoCo from one seed.
#[derive(Debug, Clone)]
pub struct Episode {
    /// Whether it fell, when, and how far it went.
    pub outcome: Outcome,
    /// What the fitness functions read.
    pub summary: EpisodeSummary,
    /// The fitness (the run's fitness function on `summary`).
    pub fitness: f64,
    /// The world it ran in (only its ground friction reaches MuJoCo).
    pub world: EpisodeWorld,
}

impl Mujoco {
    /// An evaluator for gait-mode `cfg`, running `python` (one with `mujoco`), with
    /// `threads` goal recorders and Python processes at once (0: every core). Fails at
    /// once if MuJoCo cannot replay this config (see [`corpus::mujoco_support`]).
    pub fn new(mut cfg: EnvConfig, python: PathBuf, threads: usize) -> Result<Self> {
        cfg.mode = Mode::Gait;
        corpus::mujoco_support(&cfg).map_err(|e| anyhow!("MuJoCo cannot score this env: {e}"))?;
        let len = Env::new(cfg.clone())?.action_space().len();
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().context("building the thread pool")?;
        let processes = pool.current_num_threads().max(1);
        Ok(Self { cfg, python, processes, len, pool })
    }

    /// Every genome's episode from every seed, genome-major (as
    /// [`WorldEvaluator::evaluate_worlds`]).
    pub fn episodes(&self, genomes: &[Vec<f64>], seeds: &[u64]) -> Result<Vec<Episode>> {
        let jobs: Vec<(usize, u64)> = (0..genomes.len()).flat_map(|i| seeds.iter().map(move |&s| (i, s))).collect();
        let goals: Vec<Goals> = self.pool.install(|| {
            jobs.par_iter()
                .map(|&(i, seed)| {
                    let gait = Gait::new(format!("genome {i} seed {seed}"), self.cfg.clone(), &genomes[i]);
                    corpus::goals_in(&gait, seed)
                })
                .collect::<Result<_, _>>()
        })?;
        // One Python process per core, each with its share of the gaits: MuJoCo's replay
        // is the costly part, and each gait's result is its own whatever process runs it.
        let per = goals.len().div_ceil(self.processes).max(1);
        let python = self.python.to_string_lossy().into_owned();
        let answers: Vec<Result<Vec<(Outcome, EpisodeSummary)>>> = std::thread::scope(|scope| {
            let handles: Vec<_> = goals
                .chunks(per)
                .map(|chunk| scope.spawn(|| corpus::replay_mujoco(&python, chunk).map_err(anyhow::Error::from)))
                .collect();
            handles.into_iter().map(|h| h.join().unwrap_or_else(|_| Err(anyhow!("a MuJoCo replay thread panicked")))).collect()
        });
        let mut out = Vec::with_capacity(jobs.len());
        let mut rec = goals.iter();
        for answer in answers {
            for (outcome, summary) in answer.context("replaying in MuJoCo")? {
                let goals = rec.next().ok_or_else(|| anyhow!("MuJoCo answered more gaits than were asked"))?;
                let mut fitness = self.cfg.fitness.evaluate(&summary, &self.cfg.gait_weights);
                // The network left the finite numbers before the episode's end: scored as
                // our environment scores such an episode, at most 0.
                if goals.seconds + 0.5 * goals.dt < self.cfg.episode_seconds {
                    fitness = fitness.min(0.0);
                }
                out.push(Episode { outcome, summary, fitness, world: goals.world });
            }
        }
        if out.len() != jobs.len() {
            anyhow::bail!("MuJoCo answered {} of {} gaits", out.len(), jobs.len());
        }
        Ok(out)
    }
}

impl WorldEvaluator for Mujoco {
    fn evaluate_worlds(&mut self, genomes: &[Vec<f64>], seeds: &[u64]) -> Result<Vec<Evaluation>> {
        Ok(self.episodes(genomes, seeds)?.into_iter().map(|e| Evaluation { fitness: e.fitness, sim_seconds: e.summary.duration }).collect())
    }

    fn genome_len(&self) -> usize {
        self.len
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::evaluate::InProcess;
    use cpggym_env::robot::Engine;
    use rand::{Rng, SeedableRng};

    fn free_env(seconds: f64) -> EnvConfig {
        let mut cfg = EnvConfig::preset("bioloid18-free").unwrap();
        cfg.mode = Mode::Gait;
        cfg.episode_seconds = seconds;
        cfg.sim.engine = Engine::Tree;
        cfg
    }

    /// MuJoCo is handed the goals of the gait built from the genome; that gait, replayed
    /// in the tree, must be the very episode the GA scores in the tree, or MuJoCo would
    /// judge another gait than the one the GA means.
    #[test]
    fn the_replayed_gait_is_the_gait_mode_episode() {
        let cfg = free_env(1.5);
        let eval = InProcess::new(cfg.clone(), 0, 1).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for _ in 0..2 {
            let genome: Vec<f64> = (0..eval.genome_len()).map(|_| rng.random_range(-1.0..1.0)).collect();
            let episode = eval.evaluate_at(&genome, 0).unwrap();
            let gait = Gait::new("g", cfg.clone(), &genome);
            let goals = corpus::goals(&gait).unwrap();
            let replayed = corpus::replay(&gait, Engine::Tree, &cfg.sim.contact, goals.goals.len()).unwrap();
            assert_eq!(goals.goals.len(), (1.5 / cfg.sim.dt as f64).round() as usize);
            assert_eq!(replayed.distance.to_bits(), episode.info.summary.final_forward.to_bits());
            assert_eq!(replayed.fell, episode.info.fell);
        }
    }

    /// The world's friction reaches MuJoCo; what MuJoCo cannot model is refused at once,
    /// with the key named, instead of being replayed in another world.
    #[test]
    fn worlds_reach_mujoco_or_are_refused() {
        let mut cfg = free_env(0.5);
        cfg.randomise.friction = Some([0.7, 1.3]);
        let gait = Gait::new("g", cfg.clone(), &vec![0.0; InProcess::new(cfg.clone(), 0, 1).unwrap().genome_len()]);
        let frictions: Vec<f64> = [0, 1, 2].iter().map(|&s| corpus::goals_in(&gait, s).unwrap().friction).collect();
        for (f, s) in frictions.iter().zip([0u64, 1, 2]) {
            let mut env = Env::new(cfg.clone()).unwrap();
            env.reset(Some(s)).unwrap();
            assert_eq!(*f, env.world().friction, "seed {s}");
            assert_eq!(corpus::goals_in(&gait, s).unwrap().world, *env.world(), "seed {s}: the world the goals carry");
            assert!((0.7..=1.3).contains(f));
        }
        assert!(frictions[0] != frictions[1], "the worlds differ");
        cfg.randomise.mass_scale = Some([0.9, 1.1]);
        let e = Mujoco::new(cfg.clone(), "python3".into(), 1).err().expect("refused").to_string();
        assert!(e.contains("randomise.mass_scale"), "{e}");
        cfg.randomise.mass_scale = None;
        cfg.sim.support = cpggym_env::robot::support::Support::Rods4;
        let e = Mujoco::new(cfg, "python3".into(), 1).err().expect("refused").to_string();
        assert!(e.contains("support"), "{e}");
    }
}
