//! What `gvf-tools eval-predictions` runs on: its command-line arguments and the models it
//! loads (card, card path and network), shared by the evaluation and its reports.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use gvf_core::model_card::ModelCard;
use gvf_train::card::{read_card, verify_card};
use gvf_train::net::GvfNet;
use gvf_train::onnx_import::load_onnx;
use gvf_train::run::cards_in;

/// Arguments of `gvf-tools eval-predictions`.
#[derive(clap::Args, Debug, Clone)]
pub struct EvalArgs {
    /// Folder with NAME.onnx + NAME.card.json (one per cumulant).
    #[arg(long, default_value = "models")]
    pub models: PathBuf,
    /// Output folder for eval.csv, eval.md and the plots.
    #[arg(long)]
    pub out: PathBuf,
    /// Held-out episodes per scenario.
    #[arg(long, default_value_t = 8)]
    pub episodes: u64,
    /// Seed of the held-out episodes (distinct seed stream from training).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Alarm threshold beta for the lead times.
    #[arg(long, default_value_t = 0.5)]
    pub beta: f32,
    /// Do not write the metrics back into the cards.
    #[arg(long)]
    pub no_update_cards: bool,
    /// Also write the model README (training commands, metrics, date) here.
    #[arg(long, value_name = "FILE")]
    pub readme: Option<PathBuf>,
    /// Also copy the Figure-3 PNGs into this folder (e.g. docs/img).
    #[arg(long, value_name = "DIR")]
    pub docs_img: Option<PathBuf>,
}

/// A loaded model.
pub struct Loaded {
    /// Card path.
    pub card_path: PathBuf,
    /// Card.
    pub card: ModelCard,
    /// Network (the ONNX file's weights).
    pub net: GvfNet,
}

/// Loads and verifies every card in `dir` and its ONNX network.
pub fn load_models(dir: &Path) -> Result<Vec<Loaded>> {
    let mut out = Vec::new();
    for card_path in cards_in(dir)? {
        let card = read_card(&card_path)?;
        verify_card(&card, dir).with_context(|| format!("{}", card_path.display()))?;
        let net = load_onnx(&dir.join(&card.onnx_file))?;
        out.push(Loaded {
            card_path,
            card,
            net,
        });
    }
    if out.is_empty() {
        bail!("no *.card.json in {}", dir.display());
    }
    Ok(out)
}
