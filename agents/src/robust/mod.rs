//! Robust scoring: a genome's fitness over several engines and randomised worlds, taken
//! at its worst (or at a low quantile), so that a gait has to hold everywhere to win.
//!
//! World 0 is the evaluation seed itself; worlds 1, 2, … are the first numbers of a
//! ChaCha8 stream seeded with it, so the worlds follow from the seed and a run repeats
//! bit for bit. Every engine runs the same worlds (a world is drawn from its seed alone,
//! whatever the engine). With one engine and one world the score is the plain fitness.

pub mod config;
pub mod mujoco;

pub use config::{RobustConfig, RobustEngine, Score, MAX_WORLDS};

use crate::evaluate::{Evaluator, WorldEvaluator};
use crate::ga::Evaluation;
use anyhow::Result;

/// Scores each genome over every engine's evaluator and every world.
pub struct Robust {
    engines: Vec<Box<dyn WorldEvaluator>>,
    seeds: Vec<u64>,
    score: Score,
}

impl Robust {
    /// A robust evaluator over one evaluator per engine (each built for its engine),
    /// the worlds of `seeds`, scored by `score`.
    pub fn new(engines: Vec<Box<dyn WorldEvaluator>>, seeds: Vec<u64>, score: Score) -> Result<Self> {
        let lens: Vec<usize> = engines.iter().map(|e| e.genome_len()).collect();
        if lens.is_empty() || seeds.is_empty() {
            anyhow::bail!("robust scoring needs at least one engine and one world");
        }
        if lens.iter().any(|&l| l != lens[0]) {
            anyhow::bail!("the engines' genomes differ in length ({lens:?})");
        }
        Ok(Self { engines, seeds, score })
    }

    /// Every genome's fitness in every engine and world: `out[i]` lists genome `i`'s,
    /// engine-major (all worlds of the first engine, then of the next).
    pub fn fitnesses(&mut self, genomes: &[Vec<f64>]) -> Result<(Vec<Vec<f64>>, Vec<f64>)> {
        let w = self.seeds.len();
        let mut fitness = vec![Vec::with_capacity(w * self.engines.len()); genomes.len()];
        let mut sim = vec![0.0; genomes.len()];
        for e in &mut self.engines {
            let evals = e.evaluate_worlds(genomes, &self.seeds)?;
            if evals.len() != genomes.len() * w {
                anyhow::bail!("an engine returned {} episodes for {} genomes in {w} worlds", evals.len(), genomes.len());
            }
            for (j, ev) in evals.into_iter().enumerate() {
                fitness[j / w].push(ev.fitness);
                sim[j / w] += ev.sim_seconds;
            }
        }
        Ok((fitness, sim))
    }
}

impl Evaluator for Robust {
    /// Each genome's score; its simulated seconds are those of all its episodes.
    fn evaluate(&mut self, genomes: &[Vec<f64>]) -> Result<Vec<Evaluation>> {
        let (fitness, sim) = self.fitnesses(genomes)?;
        Ok(fitness.iter().zip(sim).map(|(f, s)| Evaluation { fitness: self.score.of(f), sim_seconds: s }).collect())
    }

    fn genome_len(&self) -> usize {
        self.engines.first().map_or(0, |e| e.genome_len())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A stand-in whose fitness is a function of the genome's first gene and the seed.
    struct Table(fn(f64, u64) -> f64);

    impl WorldEvaluator for Table {
        fn evaluate_worlds(&mut self, genomes: &[Vec<f64>], seeds: &[u64]) -> Result<Vec<Evaluation>> {
            let f = self.0;
            Ok(genomes.iter().flat_map(|g| seeds.iter().map(move |&s| Evaluation { fitness: f(g[0], s), sim_seconds: 1.0 })).collect())
        }
        fn genome_len(&self) -> usize {
            1
        }
    }

    #[test]
    fn min_and_quantile_follow_their_definitions() {
        let f = [3.0, -1.0, 2.0, 0.5, f64::NAN];
        assert_eq!(Score::Min.of(&f), f64::NEG_INFINITY, "a failed episode is the worst");
        let f = [3.0, -1.0, 2.0, 0.5, 1.0];
        assert_eq!(Score::Min.of(&f), -1.0);
        // Sorted: -1, 0.5, 1, 2, 3; q = 0.25 sits at rank 1 exactly, q = 0.3 at 1.2.
        assert_eq!(Score::Quantile(0.25).of(&f), 0.5);
        assert!((Score::Quantile(0.3).of(&f) - (0.5 + 0.2 * 0.5)).abs() < 1e-12);
        assert_eq!(Score::Quantile(0.0).of(&f), -1.0);
        assert_eq!(Score::Quantile(1.0).of(&f), 3.0);
        assert_eq!(Score::Quantile(0.5).of(&[7.0]), 7.0);
        assert_eq!("min".parse::<Score>().unwrap(), Score::Min);
        assert_eq!("0.25".parse::<Score>().unwrap(), Score::Quantile(0.25));
        assert_eq!("1.5".parse::<Score>().unwrap_err().key, "ga.robust.score");
    }

    #[test]
    fn a_gait_that_falls_in_one_world_loses_to_one_that_holds_in_all() {
        // Genome 0.9 walks far in the nominal world (the evaluation seed, 5) and falls in
        // the others; genome 0.1 walks less, everywhere.
        let fitness = |g: f64, s: u64| if g > 0.5 { if s == 5 { 2.0 } else { -1.0 } } else { 0.6 };
        let genomes = vec![vec![0.9], vec![0.1]];
        let cfg = RobustConfig { worlds: 3, ..RobustConfig::default() };
        let plain = Robust::new(vec![Box::new(Table(fitness))], RobustConfig::default().seeds(5), Score::Min).unwrap().evaluate(&genomes).unwrap();
        assert_eq!((plain[0].fitness, plain[1].fitness), (2.0, 0.6), "in one world the faller wins");
        let robust = Robust::new(vec![Box::new(Table(fitness))], cfg.seeds(5), Score::Min).unwrap().evaluate(&genomes).unwrap();
        assert_eq!((robust[0].fitness, robust[1].fitness), (-1.0, 0.6));
        assert_eq!(crate::ga::best_index(&[robust[0].fitness, robust[1].fitness]), 1, "robustly, the one that holds wins");
        assert_eq!(robust[0].sim_seconds, 3.0, "every episode's time counts");
        // Two engines: the worlds of both count.
        let two = Robust::new(vec![Box::new(Table(|_, _| 1.0)), Box::new(Table(fitness))], cfg.seeds(5), Score::Min).unwrap().evaluate(&genomes).unwrap();
        assert_eq!((two[0].fitness, two[1].fitness), (-1.0, 0.6));
    }

    #[test]
    fn worlds_follow_the_seed_and_world_zero_is_the_seed() {
        let cfg = RobustConfig { worlds: 4, ..RobustConfig::default() };
        let s = cfg.seeds(9);
        assert_eq!(s, cfg.seeds(9));
        assert_eq!(s[0], 9);
        assert_ne!(s, cfg.seeds(10));
        let mut unique = s.clone();
        unique.dedup();
        assert_eq!(unique.len(), 4);
        assert_eq!(RobustConfig::default().seeds(9), [9]);
    }

    #[test]
    fn bad_tables_name_their_key() {
        let bad = [
            (RobustConfig { worlds: 0, ..RobustConfig::default() }, "ga.robust.worlds"),
            (RobustConfig { worlds: 65, ..RobustConfig::default() }, "ga.robust.worlds"),
            (RobustConfig { engines: vec![RobustEngine::Tree, RobustEngine::Tree], ..RobustConfig::default() }, "ga.robust.engines"),
            (RobustConfig { score: Score::Quantile(-0.1), ..RobustConfig::default() }, "ga.robust.score"),
            (RobustConfig { score: Score::Quantile(f64::NAN), ..RobustConfig::default() }, "ga.robust.score"),
        ];
        for (cfg, key) in bad {
            assert_eq!(cfg.validate().unwrap_err().key, key);
        }
        let toml_cfg: RobustConfig = toml::from_str("engines = [\"tree\", \"rapier\"]\nworlds = 4\nscore = { quantile = 0.25 }\n").unwrap();
        assert_eq!(toml_cfg, RobustConfig { engines: vec![RobustEngine::Tree, RobustEngine::Rapier], worlds: 4, score: Score::Quantile(0.25) });
        assert_eq!(toml::from_str::<RobustConfig>("score = \"min\"\n").unwrap().score, Score::Min);
    }
}
