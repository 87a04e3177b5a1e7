use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Run directories to compare (their report.json).
    #[arg(required = true, num_args = 1..)]
    runs: Vec<PathBuf>,
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let mut columns = Vec::new();
    for dir in &args.runs {
        let path = dir.join("report.json");
        if !path.exists() {
            return Err(super::bad_input(format!("{} has no report.json (is it a run directory?)", dir.display())));
        }
        let text =
            s2s_data::read_regular_text(&path, 64 << 20).map_err(|error| super::bad_input(format!("cannot read {}: {error}", path.display())))?;
        let json: serde_json::Value =
            serde_json::from_str(&text).map_err(|error| super::bad_input(format!("{} is not a report (not JSON: {error})", path.display())))?;
        if !json["iterations"].is_array() {
            return Err(super::bad_input(format!("{} is not a report: it has no \"iterations\" list", path.display())));
        }
        for row in json["iterations"].as_array().into_iter().flatten() {
            let rate = &row["success_rate"];
            if !rate.is_null() && !rate.as_f64().is_some_and(|r| (0.0..=1.0).contains(&r)) {
                return Err(super::bad_input(format!(
                    "{} is not a sound report: iteration {} has success_rate {rate}, not a rate 0-1",
                    path.display(),
                    row["iteration"]
                )));
            }
        }
        let label = format!("{} ({})", dir.display(), json["config"]["verifier"].as_str().unwrap_or("?"));
        columns.push((label, json["iterations"].as_array().cloned().unwrap_or_default()));
    }
    let mut keys: Vec<(u64, String)> = columns
        .iter()
        .flat_map(|(_, rows)| rows.iter().map(|r| (r["iteration"].as_u64().unwrap_or(0), r["task"].as_str().unwrap_or("").to_string())))
        .collect();
    keys.sort();
    keys.dedup();
    if args.json {
        let table: Vec<_> = keys
            .iter()
            .map(|(iteration, task)| {
                let rates: Vec<_> = columns
                    .iter()
                    .map(|(label, rows)| {
                        let rate = rows
                            .iter()
                            .find(|r| r["iteration"].as_u64() == Some(*iteration) && r["task"] == task.as_str())
                            .map(|r| r["success_rate"].clone());
                        serde_json::json!({"run": label, "success_rate": rate})
                    })
                    .collect();
                serde_json::json!({"iteration": iteration, "task": task, "runs": rates})
            })
            .collect();
        println!("{}", serde_json::json!({ "rows": table }));
        return Ok(());
    }
    let header: Vec<&str> = columns.iter().map(|(label, _)| label.as_str()).collect();
    println!("| iteration | task | {} |", header.join(" | "));
    println!("|---|---|{}", "---|".repeat(header.len()));
    for (iteration, task) in &keys {
        let cells: Vec<String> = columns
            .iter()
            .map(|(_, rows)| {
                rows.iter()
                    .find(|r| r["iteration"].as_u64() == Some(*iteration) && r["task"] == task.as_str())
                    .and_then(|r| r["success_rate"].as_f64())
                    .map_or("-".to_string(), |rate| format!("{:.1}%", rate * 100.0))
            })
            .collect();
        println!("| {iteration} | {task} | {} |", cells.join(" | "));
    }
    Ok(())
}
