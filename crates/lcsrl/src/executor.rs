//! The training loop as an executor with observers (argmin's shape): a run only steps
//! (`learn::run::Run::step`); the [`Executor`] loops until the run is done and hands
//! every iteration to its observers in the order they were added — in `lcsrl train` the run
//! folder's writer, the Python package's callback, the progress bar and the summary.

use anyhow::Result;

use learn::run::{IterMetrics, Run};
use trifinger::Task;

/// What watches a training run.
pub trait Observe {
    /// Before this process's first iteration.
    fn observe_init(&mut self, _run: &Run) -> Result<()> {
        Ok(())
    }
    /// After each iteration; an error stops the run there (what earlier observers saved
    /// stays, so the run resumes from it).
    fn observe_iter(&mut self, run: &mut Run, m: &IterMetrics) -> Result<()>;
    /// After the last iteration.
    fn observe_final(&mut self, _run: &Run) -> Result<()> {
        Ok(())
    }
}

/// Steps a run on its task to the end, notifying the observers.
pub struct Executor<'a> {
    run: Run,
    task: &'a Task,
    observers: Vec<Box<dyn Observe + 'a>>,
}

impl<'a> Executor<'a> {
    pub fn new(run: Run, task: &'a Task) -> Self {
        Self {
            run,
            task,
            observers: Vec::new(),
        }
    }

    /// Adds an observer after those already added.
    pub fn add_observer(mut self, o: impl Observe + 'a) -> Self {
        self.observers.push(Box::new(o));
        self
    }

    /// Runs every remaining iteration; returns the finished run.
    pub fn run(mut self) -> Result<Run> {
        for o in &mut self.observers {
            o.observe_init(&self.run)?;
        }
        while !self.run.is_done() {
            let m = self.run.step(self.task)?;
            for o in &mut self.observers {
                o.observe_iter(&mut self.run, &m)?;
            }
        }
        for o in &mut self.observers {
            o.observe_final(&self.run)?;
        }
        Ok(self.run)
    }
}

/// An observer from a closure called after each iteration (the Python package's progress
/// callback).
pub struct Callback<F>(pub F);

impl<F: FnMut(&IterMetrics) -> Result<()>> Observe for Callback<F> {
    fn observe_iter(&mut self, _run: &mut Run, m: &IterMetrics) -> Result<()> {
        (self.0)(m)
    }
}
