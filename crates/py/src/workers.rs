//! The threads a vector environment steps its environments on.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

use trifinger::Env;

/// The threads a vector environment steps on: the calling thread and `n − 1` pool threads,
/// each claiming the next environment until none is left. (Rayon's `install` from outside the
/// pool left the caller idle while one pool thread woke, split the work and woke another,
/// then woke the caller: three hand-offs per step where this has one each way.)
pub(crate) struct Workers {
    pool: Option<rayon::ThreadPool>,
    pub n: usize,
}

impl Workers {
    pub fn new(n: usize) -> Result<Self, String> {
        let pool = if n > 1 {
            Some(
                rayon::ThreadPoolBuilder::new()
                    .num_threads(n - 1)
                    .thread_name(|i| format!("lcsrl-env-{i}"))
                    .build()
                    .map_err(|e| format!("cannot start {n} workers: {e}"))?,
            )
        } else {
            None
        };
        Ok(Self { pool, n })
    }

    /// `f` on every environment; the results in the environments' order.
    pub fn each<T: Send>(
        &self,
        envs: &mut [Env],
        f: impl Fn(usize, &mut Env) -> T + Sync + Send,
    ) -> Vec<T> {
        let Some(pool) = &self.pool else {
            return envs.iter_mut().enumerate().map(|(i, e)| f(i, e)).collect();
        };
        let n = envs.len();
        let slots: Vec<Mutex<(&mut Env, Option<T>)>> =
            envs.iter_mut().map(|e| Mutex::new((e, None))).collect();
        let next = AtomicUsize::new(0);
        let work = || loop {
            let i = next.fetch_add(1, Ordering::Relaxed);
            if i >= n {
                break;
            }
            let mut slot = slots[i].lock().unwrap_or_else(|e| e.into_inner());
            let r = f(i, &mut *slot.0);
            slot.1 = Some(r);
        };
        pool.in_place_scope(|scope| {
            for _ in 1..self.n {
                scope.spawn(|_| work());
            }
            work();
        });
        slots
            .into_iter()
            .map(|m| {
                let (_, r) = m.into_inner().unwrap_or_else(|e| e.into_inner());
                r.expect("every environment claimed once")
            })
            .collect()
    }
}
