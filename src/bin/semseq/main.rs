//! The `semseq` binary: parse, run, print the one error. It owns the command line ([`cli`]) and
//! the exit codes ([`exit`]): 0 success, 1 the run failed on valid input (writing outputs,
//! numerics) or `semseq diff` found a difference, 2 usage or input error (clap's usage errors
//! too).

#![warn(clippy::too_many_lines)]

mod cli;
mod exit;

use std::process::ExitCode;

use clap::Parser;
use cli::{Cli, Command};

fn main() -> ExitCode {
    let cli = Cli::parse();
    let level = match cli.verbose {
        0 => "warn",
        1 => "info",
        _ => "debug",
    };
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or(level)).format_timestamp(None).init();
    // Settings named in warnings and in the reasons inside errors read as this binary's flags.
    semseq::setting::set_wording(exit::flag_words);
    let code = match run(cli) {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::from(1),
        Err(e) => {
            // semseq's messages already carry their causes ("cannot read X: No such file").
            eprintln!("semseq: error: {}", exit::message(&e));
            ExitCode::from(exit::code(&e))
        }
    };
    // For tests that bound memory (tests/integration/hostile_inputs.rs): the process's peak resident set.
    if std::env::var_os("SEMSEQ_REPORT_PEAK_RSS").is_some() {
        if let Some(bytes) = semseq::timing::peak_rss_bytes() {
            eprintln!("semseq: peak RSS {} kB", bytes / 1024);
        }
    }
    code
}

/// Ok(false): `semseq diff` found a difference.
fn run(cli: Cli) -> anyhow::Result<bool> {
    match cli.command {
        Command::Run(args) => {
            let cfg = args.into_config()?;
            let report = semseq::command::run::execute(&cfg)?;
            print_out(&format!("{report}\n"))?;
        }
        Command::Import(args) => {
            let report = semseq::command::import::import(&args.into_options())?;
            print_out(&format!("{report}\n"))?;
        }
        Command::Info(args) => {
            let info = semseq::command::info::describe(&args.file)?;
            print_out(&if args.json { format!("{}\n", info.to_json()) } else { info.to_string() })?;
        }
        Command::Attributes(args) => {
            let cfg = args.into_config();
            let r = semseq::command::attributes::compute_recording(&cfg)?;
            let (h, w) = r.input_size;
            print_out(&format!(
                "frames:     {} on {}\nmodel:      {} ({} x {} input, D = {}, transform {})\ntime:       {:.2} s ({:.1} frames/s)\nwrote {}\n",
                r.frames,
                r.image_topic,
                semseq::display::display_path(&cfg.model),
                h,
                w,
                r.dims,
                r.transform.name(),
                r.seconds,
                r.frames as f64 / r.seconds.max(1e-9),
                semseq::display::display_path(&cfg.out)
            ))?;
        }
        Command::Descriptors(args) => {
            let cfg = args.into_config();
            let r = semseq::command::descriptors::compute_descriptors(&cfg)?;
            let (h, w) = r.input_size;
            print_out(&format!(
                "frames:     {} on {}\nmodel:      {} ({} x {} input, D = {})\ninference:  {:.2} s ({:.1} frames/s, decoding and preprocessing included)\ntime:       {:.2} s\nwrote {}\n",
                r.frames,
                r.image_topic,
                semseq::display::display_path(&cfg.model),
                h,
                w,
                r.dims,
                r.inference_seconds,
                r.frames as f64 / r.inference_seconds.max(1e-9),
                r.seconds,
                semseq::display::display_path(&cfg.out)
            ))?;
        }
        Command::Eval(args) => {
            let outcome = semseq::command::eval::execute(&args.into_config())?;
            print_out(&format!("{outcome}\n"))?;
        }
        Command::Sweep(args) => {
            let outcome = semseq::command::sweep::execute(&args.into_config()?)?;
            print_out(&format!("{outcome}\n"))?;
        }
        Command::Layout(args) => {
            let cfg = args.into_config();
            semseq::command::layout::write_layout(&cfg)?;
            print_out(&format!("wrote {}\n", semseq::display::display_path(&cfg.out)))?;
        }
        Command::Merge(args) => {
            let report = semseq::command::merge::execute(&args.into_config())?;
            print_out(&format!("{report}\n"))?;
        }
        Command::Diff(args) => {
            let json = args.json;
            let report = semseq::command::diff::execute(&args.into_config())?;
            print_out(&if json { format!("{}\n", report.to_json()) } else { report.to_string() })?;
            return Ok(report.equal);
        }
    }
    Ok(true)
}

/// Results to stdout; a closed pipe (`semseq info x.mcap | head`) is not an error.
fn print_out(text: &str) -> anyhow::Result<()> {
    use std::io::Write;
    let mut out = std::io::stdout().lock();
    match out.write_all(text.as_bytes()).and_then(|()| out.flush()) {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => Err(anyhow::anyhow!("cannot write to stdout: {e}")),
        _ => Ok(()),
    }
}
