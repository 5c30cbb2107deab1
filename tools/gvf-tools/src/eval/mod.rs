//! `gvf-tools eval-predictions`: score the shipped GVFs on held-out seeds of every scenario with
//! the ego following the target policy pi: RMSE and correlation against the realised returns,
//! ROC AUC of `prediction < beta` for "unsafe within the horizon", alarm lead times; prints a
//! table, writes CSV/Markdown and Figure-3-style plots, and records the metrics in the cards.

mod inputs;
mod plot;
mod report;

use std::collections::BTreeMap;

use anyhow::{Context, Result};
use gvf_core::cumulant::{Cumulant, GAMMAS};
use gvf_core::model_card::ModelCard;
use gvf_train::card::write_card;
use gvf_train::evaluate::{
    default_cases, run_case, run_case_driven, score, AccCaDriver, EvalEpisode,
};
use gvf_train::policies::CorePolicies;
use gvf_train::run::TAIL_TOLERANCE;

use inputs::load_models;
pub use inputs::EvalArgs;
use report::{fig3, write_reports, Row};

fn episodes(
    args: &EvalArgs,
    traffic: bool,
    policy_card: &ModelCard,
) -> Result<Vec<(String, Vec<EvalEpisode>)>> {
    let mut out = Vec::new();
    for case in default_cases()? {
        let mut pol = CorePolicies::new(
            policy_card.behaviour_policy,
            policy_card.target_policy,
            args.seed ^ 0xe7a1,
        );
        let eps = (0..args.episodes)
            .map(|k| run_case(&case, k, args.seed, traffic, &mut pol))
            .collect::<gvf_train::Result<Vec<_>>>()?;
        out.push((case.name.clone(), eps));
    }
    Ok(out)
}

/// Entry point of the `eval-predictions` command.
pub fn run(args: &EvalArgs) -> Result<()> {
    gvf_train::single_threaded_candle();
    let mut models = load_models(&args.models)?;
    std::fs::create_dir_all(&args.out)?;
    let first = models[0].card.clone();
    let with_traffic = episodes(args, true, &first)?;
    let no_traffic = if models.iter().any(|m| m.card.cumulant == Cumulant::Speed) {
        episodes(args, false, &first)?
    } else {
        Vec::new()
    };
    let mut rows = Vec::new();
    for m in &models {
        let sets = if m.card.cumulant == Cumulant::Speed {
            &no_traffic
        } else {
            &with_traffic
        };
        let mut all = Vec::new();
        for (case, eps) in sets {
            let stats = score(
                &m.net,
                m.card.cumulant,
                &GAMMAS,
                eps,
                args.beta,
                TAIL_TOLERANCE,
            )?;
            rows.push(Row::new(m.card.cumulant, case, eps.len(), stats));
            all.extend(eps.iter().cloned());
        }
        let stats = score(
            &m.net,
            m.card.cumulant,
            &GAMMAS,
            &all,
            args.beta,
            TAIL_TOLERANCE,
        )?;
        rows.push(Row::new(m.card.cumulant, "all", all.len(), stats));
    }
    let front = models.iter().find(|m| m.card.cumulant == Cumulant::Front);
    let rear = models.iter().find(|m| m.card.cumulant == Cumulant::Rear);
    let mut figures = Vec::new();
    if let (Some(f), Some(r)) = (front, rear) {
        // As in the paper's Fig. 3, ACC/CA drives (the first held-out episode of each case):
        // the predictions of the action it applies, along a drive that brakes for the lead.
        for case in default_cases()?
            .into_iter()
            .filter(|c| c.name == "emergency-stop" || c.name == "follow-and-stop")
        {
            let ep = run_case_driven(&case, 0, args.seed, true, &mut AccCaDriver::new()?)?;
            figures.extend(fig3(&args.out, &case.name, "ACC/CA", &ep, &f.net, &r.net)?);
        }
    }
    let summary = write_reports(&args.out, &rows, args)?;
    print!("{summary}");
    if let Some(dir) = &args.docs_img {
        std::fs::create_dir_all(dir)?;
        for f in figures
            .iter()
            .filter(|f| f.extension().is_some_and(|e| e == "png"))
        {
            let name = f.file_name().context("figure name")?;
            std::fs::copy(f, dir.join(name))?;
        }
    }
    if !args.no_update_cards {
        for m in &mut models {
            let mut metrics: BTreeMap<String, f64> = m
                .card
                .metrics
                .iter()
                .filter(|(k, _)| !k.starts_with("eval."))
                .map(|(k, v)| (k.clone(), *v))
                .collect();
            for r in rows.iter().filter(|r| r.cumulant == m.card.cumulant) {
                r.insert_metrics(&mut metrics);
            }
            metrics.insert("eval.episodes_per_case".into(), args.episodes as f64);
            metrics.insert("eval.beta".into(), args.beta as f64);
            metrics.insert("eval.seed".into(), args.seed as f64);
            m.card.metrics = metrics;
            write_card(&m.card_path, &m.card)?;
        }
    }
    if let Some(readme) = &args.readme {
        report::write_readme(readme, &rows, &models, args)?;
    }
    Ok(())
}
