use s2s_policy::SuperTinyConfig;

#[derive(clap::Subcommand)]
pub enum Command {
    /// Parameter count and shape of a model preset: the collector's or the target's (--family).
    Info(InfoArgs),
}

#[derive(clap::Args)]
pub struct InfoArgs {
    /// `super-tiny` (the collector; presets paper, cpu) or `flow-matching` (the target model;
    /// presets cpu, gpu).
    #[arg(long, default_value = "super-tiny")]
    family: String,
    /// `paper` or `cpu` (collector), `cpu` or `gpu` (target).
    #[arg(long, default_value = "cpu")]
    preset: String,
    /// Print one JSON object (preset, parameters, ...).
    #[arg(long)]
    json: bool,
}

/// t5-small's encoder (vocabulary 32128, d_model 512, 6 blocks, d_ff 2048), frozen; counted
/// analytically since its weights are the user's to supply.
pub const T5_SMALL_ENCODER_PARAMETERS: usize = 32128 * 512 + 6 * (4 * 512 * 512 + 2 * 512 * 2048 + 2 * 512) + 32 * 8 + 512;

pub fn run(command: Command) -> anyhow::Result<()> {
    let Command::Info(args) = command;
    match args.family.as_str() {
        "super-tiny" => {}
        "flow-matching" => return flow_info(&args),
        other => return Err(super::bad_input(format!("--family '{other}' is not one of {}", s2s_policy::PolicyFamily::NAMES))),
    }
    // The built-in tasks' shapes: 2 cameras, 8-dim state and action.
    let config = SuperTinyConfig::preset(&args.preset, 2, 8, 8).ok_or_else(|| s2s_policy::PolicyError::UnknownPreset(args.preset.clone()))?;
    let trainable = s2s_policy::parameter_count(&config);
    let total = trainable + T5_SMALL_ENCODER_PARAMETERS;
    if args.json {
        println!(
            "{}",
            serde_json::json!({
                "family": "super-tiny",
                "preset": args.preset,
                "parameters": total,
                "trainable_parameters": trainable,
                "text_encoder_parameters": T5_SMALL_ENCODER_PARAMETERS,
                "image_size": config.image_size,
                "chunk_len": config.chunk_len,
                "d_model": config.d_model,
                "memory_tokens": config.memory_tokens(),
                "config": config,
            })
        );
    } else {
        println!("preset          {}", args.preset);
        println!(
            "parameters      {:.2}M ({:.2}M trained + {:.2}M frozen t5-small encoder)",
            total as f64 / 1e6,
            trainable as f64 / 1e6,
            T5_SMALL_ENCODER_PARAMETERS as f64 / 1e6
        );
        println!("image           {0}x{0}, {1} cameras, {2} memory tokens", config.image_size, config.cameras, config.memory_tokens());
        println!("decoder         d_model {}, {} layers, {} heads, K = {}", config.d_model, config.decoder_layers, config.heads, config.chunk_len);
    }
    Ok(())
}

fn flow_info(args: &InfoArgs) -> anyhow::Result<()> {
    let config = s2s_policy::flow::FlowConfig::preset(&args.preset, 2, 8, 8).ok_or_else(|| {
        super::bad_input(format!("--preset '{}' is not a target-model preset ({})", args.preset, s2s_policy::flow::FlowConfig::PRESETS))
    })?;
    let trainable = s2s_policy::flow_parameter_count(&config);
    let base = &config.base;
    if args.json {
        println!(
            "{}",
            serde_json::json!({
                "family": "flow-matching",
                "preset": args.preset,
                "parameters": trainable + T5_SMALL_ENCODER_PARAMETERS,
                "trainable_parameters": trainable,
                "text_encoder_parameters": T5_SMALL_ENCODER_PARAMETERS,
                "image_size": base.image_size,
                "horizon": base.chunk_len,
                "n_action_steps": config.flow.n_action_steps,
                "euler_steps": config.flow.euler_steps,
                "noise_scale": config.flow.noise_scale,
                "noise_draws": config.flow.noise_draws,
                "d_model": base.d_model,
                "config": config,
            })
        );
    } else {
        println!("family          flow-matching (target model)");
        println!("preset          {}", args.preset);
        println!(
            "parameters      {:.2}M trained (+ {:.2}M frozen t5-small encoder)",
            trainable as f64 / 1e6,
            T5_SMALL_ENCODER_PARAMETERS as f64 / 1e6
        );
        println!("image           {0}x{0}, {1} cameras", base.image_size, base.cameras);
        println!(
            "layers          context {}, action expert {} (d_model {}, {} heads); horizon H = {}, executes {}, {} Euler steps",
            config.flow.context_layers,
            base.decoder_layers,
            base.d_model,
            base.heads,
            base.chunk_len,
            config.flow.n_action_steps,
            config.flow.euler_steps
        );
        println!("noise scale     {} (1 samples as SmolVLA does; 0 is deterministic)", config.flow.noise_scale);
        println!("noise draws     {} (time, noise) pair(s) per training sample", config.flow.noise_draws);
    }
    Ok(())
}
