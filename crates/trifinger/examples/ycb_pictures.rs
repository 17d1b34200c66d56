//! A picture of each YCB object in its task: one push-policy rollout per object (seed 1), its
//! frame `--frame` (default: the last) as `OUT/<task>.png`.
//!
//! ```text
//! cargo run --release -p trifinger --example ycb_pictures -- docs/img
//! ```

use trifinger::policy::PushPolicy;
use trifinger::render::{write_png, Frame};
use trifinger::{Env, Task};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = std::path::PathBuf::from(std::env::args().nth(1).unwrap_or("docs/img".into()));
    std::fs::create_dir_all(&out)?;
    for name in ["sugar-box", "fish-can", "mug", "wrench", "clamp", "banana"] {
        let task = Task::builtin(name)?;
        let mut env = Env::new(&task)?;
        env.reset(1, None);
        let mut policy = PushPolicy::new(&task);
        let mut frames = vec![Frame::from_env(&env)];
        for _ in 0..task.episode_len {
            let u = policy.act(&env.state(), &env.goal());
            env.step(&u)?;
            frames.push(Frame::from_env(&env));
        }
        let path = out.join(format!("{name}.png"));
        write_png(&path, &task, &env.goal(), &frames, frames.len() - 1)?;
        println!("{}", path.display());
    }
    Ok(())
}
