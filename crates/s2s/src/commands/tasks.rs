use s2s_sim::{BUILTIN_TASKS, Task};

#[derive(clap::Args)]
pub struct Args {
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let tasks: Vec<Task> = BUILTIN_TASKS.iter().map(|name| Task::load(name)).collect::<Result<_, _>>()?;
    if args.json {
        let list: Vec<_> = tasks
            .iter()
            .map(|task| {
                serde_json::json!({
                    "name": task.spec.name,
                    "instruction": task.spec.instruction,
                    "control_hz": task.spec.control_hz,
                    "max_steps": task.spec.max_steps,
                    "grid_points": task.evaluation_grid().len(),
                })
            })
            .collect();
        println!("{}", serde_json::json!({ "tasks": list }));
        return Ok(());
    }
    for task in &tasks {
        let area = &task.spec.start_area;
        println!(
            "{:<16} {}  [start {:.0}x{:.0} cm, grid {}, {} Hz]",
            task.spec.name,
            task.spec.instruction,
            (area.x_max_m - area.x_min_m) * 100.0,
            (area.y_max_m - area.y_min_m) * 100.0,
            task.evaluation_grid().len(),
            task.spec.control_hz
        );
    }
    Ok(())
}
