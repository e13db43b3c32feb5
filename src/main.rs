//! `causarm experiment-N [--preset smoke|quick|thesis] [--seed S] [--config FILE] [--print-config]
//! [--out DIR] [--stage ...]`.
//! Usually started through `cargo xtask experiment-N`, which installs MuJoCo first.

use anyhow::Result;
use causarm::render::ClipSpec;
use causarm::{Experiment, ExperimentPlan, Preset, Stage, Task, run};
use clap::{Args, Parser, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};
use std::path::PathBuf;

#[derive(Parser)]
#[command(name = "causarm", about = "causarm experiments")]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Args)]
struct ExperimentArgs {
    /// Run size.
    #[arg(long, value_enum, default_value = "quick")]
    preset: Preset,
    /// Run seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Where run directories go.
    #[arg(long, default_value = "runs")]
    out: PathBuf,
    /// Where to stop: `all` (data, models, report) or `datagen` (the data only).
    #[arg(long, value_enum, default_value = "all")]
    stage: Stage,
    /// Run this config (TOML, as `--print-config` prints it) instead of a preset's; the run goes
    /// to `OUT/experiment-N/<file stem>/`.
    #[arg(long, conflicts_with_all = ["preset", "seed"])]
    config: Option<PathBuf>,
    /// Print the preset's config as TOML and exit.
    #[arg(long)]
    print_config: bool,
}

/// What `causarm render` draws (defaults: [`ClipSpec::default`]).
#[derive(Args)]
struct RenderArgs {
    /// The run directory (`runs/experiment-N/<preset>-seed<S>`).
    run: PathBuf,
    /// The episode (its index in the run).
    #[arg(long, default_value_t = ClipSpec::default().episode)]
    episode: u64,
    /// The camera: front, side or top.
    #[arg(long, default_value_t = ClipSpec::default().camera)]
    camera: String,
    /// Frame width (px).
    #[arg(long, default_value_t = ClipSpec::default().width)]
    width: u32,
    /// Frame height (px).
    #[arg(long, default_value_t = ClipSpec::default().height)]
    height: u32,
    /// The first step drawn (default: one second before the magnet first switches on, or 0).
    #[arg(long)]
    start_step: Option<usize>,
    /// Simulated seconds to draw.
    #[arg(long, default_value_t = ClipSpec::default().seconds)]
    seconds: f64,
    /// One frame every N environment steps.
    #[arg(long, default_value_t = ClipSpec::default().every)]
    every: usize,
    /// Frames on the contact sheet.
    #[arg(long, default_value_t = ClipSpec::default().sheet_frames)]
    sheet_frames: usize,
}

#[derive(Subcommand)]
enum Cmd {
    /// Experiment 1: learning kinematics (Franka Panda, motor babbling).
    #[command(name = "experiment-1")]
    Experiment1(ExperimentArgs),
    /// Experiment 2: simple intuitive physics (KUKA iiwa, magnet, one cube).
    #[command(name = "experiment-2")]
    Experiment2(ExperimentArgs),
    /// Experiment 3: planning (KUKA iiwa, magnet, two cubes).
    #[command(name = "experiment-3")]
    Experiment3(ExperimentArgs),
    /// Draw an episode of a run: an animated GIF and a contact sheet in its figures/ (needs the
    /// `render` feature: `cargo xtask render RUN` builds with it).
    Render(RenderArgs),
    /// Write a run's jobs for a scheduler: `jobs experiment-N [--preset P | --config F] --out DIR`
    /// creates the run directory with its `config.toml` and `jobs.json` (each job's id, stage,
    /// files read and written, the jobs it waits for, threads and estimated cost).
    Jobs(JobsArgs),
    /// Run one job of a run written by `causarm jobs`: `job DIR ID`. A job done before is left as
    /// it is; a job whose inputs are missing is refused, naming the job that makes them.
    Job(JobArgs),
    /// Run a goal you give with an experiment-3 run's policy: `plan RUN --goal "obj1 on obj2"` or
    /// `--goal "obj1 at 0.1,0.6"` (metres); writes `RUN/plans/<goal>.json` and, with the `render`
    /// feature (`cargo xtask plan` builds with it), the clip in `RUN/figures/`.
    Plan(PlanArgs),
}

#[derive(Args)]
struct JobsArgs {
    /// `experiment-1`, `experiment-2` or `experiment-3`.
    experiment: String,
    #[command(flatten)]
    args: ExperimentArgs,
}

#[derive(Args)]
struct JobArgs {
    /// The run directory (`OUT/experiment-N/<preset>-seed<S>`, as `causarm jobs` printed it).
    run: PathBuf,
    /// The job's id (from the run's `jobs.json`).
    id: String,
}

#[derive(Args)]
struct PlanArgs {
    /// The experiment-3 run directory (`runs/experiment-3/<preset>-seed<S>`).
    run: PathBuf,
    /// The goal: `objI on objJ`, or `objI at X,Y` (metres, world frame).
    #[arg(long)]
    goal: String,
    /// Which fresh start (a scene no recorded episode shares).
    #[arg(long, default_value_t = 0)]
    start: u64,
}

fn main() {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "warn,mujoco=error".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    if let Err(e) = real_main() {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}

fn real_main() -> Result<()> {
    let cli = Cli::parse();
    let (experiment, args) = match cli.command {
        Cmd::Experiment1(a) => (Experiment::One, a),
        Cmd::Experiment2(a) => (Experiment::Two, a),
        Cmd::Experiment3(a) => (Experiment::Three, a),
        Cmd::Render(a) => return render(a),
        Cmd::Plan(a) => return plan(a),
        Cmd::Jobs(a) => return jobs(a),
        Cmd::Job(a) => return job(a),
    };
    let plan = experiment_plan(experiment, &args)?;
    if args.print_config {
        print!("{}", plan.config.to_toml());
        return Ok(());
    }
    let t = std::time::Instant::now();
    let outcome = run(&plan, &progress)?;
    let data = &outcome.data;
    println!(
        "{experiment} ({}): run finished in {:.1} s ({} episodes, {} dropped, {} recorded steps)",
        plan.dir.file_name().and_then(|s| s.to_str()).unwrap_or("?"),
        t.elapsed().as_secs_f64(),
        data.episodes_written,
        data.episodes_dropped,
        data.steps,
    );
    let mut routine = Vec::new();
    if let Some(r) = data.pick_success_rate {
        routine.push(format!("picks held {:.1}% of {}", 100.0 * r, data.stats.pick_attempts));
    }
    if let Some(r) = data.place_success_rate {
        routine.push(format!("placements within tolerance {:.1}%", 100.0 * r));
    }
    if !routine.is_empty() {
        println!("  data: {}", routine.join(", "));
    }
    for line in &outcome.headline {
        println!("  {line}");
    }
    println!("data in {}", plan.dir.join("data").display());
    if plan.dir.join("report.md").exists() && args.stage != Stage::Datagen {
        println!("report in {}", plan.dir.join("report.md").display());
    }
    Ok(())
}

fn experiment_plan(experiment: Experiment, args: &ExperimentArgs) -> Result<ExperimentPlan> {
    match &args.config {
        Some(file) => ExperimentPlan::from_config_file(experiment, file, args.stage, &args.out),
        None => ExperimentPlan::new(experiment, args.preset, args.seed, args.stage, &args.out),
    }
}

/// A progress bar per task on the terminal.
fn progress(task: &Task) -> Box<dyn Fn(u64) + Sync> {
    let total = task.total;
    let bar = ProgressBar::new(total).with_style(
        ProgressStyle::with_template("{prefix:>8} [{bar:40}] {pos}/{len} {msg} {elapsed_precise} eta {eta}")
            .expect("valid template")
            .progress_chars("=> "),
    );
    bar.set_prefix(task.name.clone());
    bar.set_message(task.unit);
    Box::new(move |done| {
        bar.set_position(done);
        if done >= total {
            bar.finish();
        }
    })
}

/// `causarm jobs`: the run's graph, written for a scheduler.
fn jobs(a: JobsArgs) -> Result<()> {
    let experiment: Experiment = a.experiment.parse()?;
    let plan = experiment_plan(experiment, &a.args)?;
    let g = causarm::write_graph(&plan)?;
    let hours = |s: f64| s / 3600.0;
    println!(
        "{} jobs in {} (critical path {:.2} h of {:.2} h in all, estimated)",
        g.jobs.len(),
        plan.dir.join("jobs.json").display(),
        hours(g.critical_path_s()),
        hours(g.total_cost_s())
    );
    for nodes in [1, 8, 64] {
        let noun = if nodes == 1 { "node" } else { "nodes" };
        println!("  on {nodes} {noun} of 2 cores: about {:.2} h", hours(g.estimate_s(nodes, 2)));
    }
    println!("{}", plan.dir.display());
    Ok(())
}

/// `causarm job`: one job of a run.
fn job(a: JobArgs) -> Result<()> {
    let t = std::time::Instant::now();
    let ran = causarm::run_job(&a.run, &a.id, &progress)?;
    match ran {
        causarm::JobRun::Ran => println!("job {} done in {:.1} s", a.id, t.elapsed().as_secs_f64()),
        causarm::JobRun::AlreadyDone => println!("job {} was done before", a.id),
    }
    Ok(())
}

/// `causarm plan`: a user's goal, executed.
fn plan(a: PlanArgs) -> Result<()> {
    let run = causarm::RunDir::new(a.run);
    let request = causarm::goal::GoalRequest { goal: a.goal, start: a.start };
    let out = causarm::goal::run_goal(&run, &request)?;
    let j = &out.outcome.judgement;
    println!(
        "{}: {} after {} steps (cube {:.3} m from its goal, magnet {}); mapping {}",
        out.goal,
        if out.outcome.success { "placed" } else { "missed" },
        out.outcome.steps,
        j.cube_error_m,
        if j.magnet_released { "released" } else { "still on" },
        out.mapping
    );
    if let Some((gif, sheet)) = &out.clip {
        println!("clip: {}, {}", run.root().join(gif).display(), run.root().join(sheet).display());
    }
    Ok(())
}

/// `causarm render`: one clip of a recorded episode.
fn render(a: RenderArgs) -> Result<()> {
    let spec = ClipSpec {
        episode: a.episode,
        camera: a.camera,
        width: a.width,
        height: a.height,
        start_step: a.start_step,
        seconds: a.seconds,
        every: a.every,
        sheet_frames: a.sheet_frames,
    };
    spec.validate()?;
    let run = causarm::RunDir::new(&a.run);
    let config = causarm::render::run_config(&run)?;
    #[cfg(feature = "render")]
    {
        let info = causarm::render::render_clip(&run, &config, &spec)?;
        println!(
            "episode {} ({}), steps {}..={}: {} frames of {} x {} from the {} camera in {:.2} s ({:.1} frames/s drawn; \
             {:.2} s in all)",
            spec.episode,
            info.routine,
            info.steps[0],
            info.steps[1],
            info.frames,
            spec.width,
            spec.height,
            spec.camera,
            info.render_s,
            info.frames_per_s,
            info.total_s
        );
        println!("wrote {}", run.join(&info.gif).display());
        println!("wrote {}", run.join(&info.sheet).display());
        Ok(())
    }
    #[cfg(not(feature = "render"))]
    {
        let _ = config;
        anyhow::bail!(
            "this causarm binary was built without the `render` feature; `cargo xtask render RUN` builds one with it"
        )
    }
}
