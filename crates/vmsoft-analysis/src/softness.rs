//! The softness model: `S = w . z + b` on standardised features
//! `z_k = (x_k - mean_k) / std_k` (paper Sec. II, "softness", and Appendix;
//! physics.md sec. 6), and its JSON model file.
//!
//! A model file carries everything needed to apply it elsewhere: the feature
//! layout (set name and ordered names), the training means and deviations,
//! weights and bias, the label rule and windows, `C`, the cross-validation
//! scores and the scenes of the training runs. Applying it to features of
//! another layout is refused ([`AnalysisError::FeatureMismatch`]).

use serde::{Deserialize, Serialize};

use crate::svm::{CSelection, CvScores, Standardizer};
use crate::training::LabelRule;
use crate::AnalysisError;

/// The `format` string of a model file.
pub const MODEL_FORMAT: &str = "vmsoft-softness-model";

/// The model-file layout version this build reads and writes.
pub const MODEL_FORMAT_VERSION: u32 = 1;

/// One run a model was trained on.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainingRun {
    /// The trajectory path as given to `vmsoft train`.
    pub path: String,
    /// Its resolved scene (TOML).
    pub scene: String,
    /// Its `T` or `T_eff`.
    pub effective_temperature: f64,
    /// Number of cells.
    pub n_cells: usize,
    /// Rearranging samples drawn from it.
    pub positives: usize,
    /// Non-rearranging samples drawn from it.
    pub negatives: usize,
}

/// A trained softness model (the contents of `MODEL.json`).
/// Unknown fields are refused: a misspelt or foreign key is named rather
/// than silently dropped.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SoftnessModel {
    /// Always [`MODEL_FORMAT`].
    pub format: String,
    /// Layout version ([`MODEL_FORMAT_VERSION`]).
    pub format_version: u32,
    /// Version of vmsoft that trained the model.
    pub vmsoft_version: String,
    /// Identifier of the feature layout (e.g. `vmsoft-paper-34-v1`).
    pub feature_set: String,
    /// Feature names in the order of `weights`, `mean` and `std`.
    pub feature_names: Vec<String>,
    /// Training mean and deviation of each feature.
    pub standardizer: Standardizer,
    /// `w`, one weight per standardised feature.
    pub weights: Vec<f64>,
    /// `b`: `S = w . z + b`, positive on the rearranging side.
    pub bias: f64,
    /// The SVM penalty the model was fitted with.
    pub c: f64,
    /// How training samples were labelled (windows in time units).
    pub labels: LabelRule,
    /// Samples drawn per class.
    pub per_class: usize,
    /// Seed of the sampling, folds and solver order.
    pub seed: u64,
    /// Cross-validation scores at `c`.
    pub cross_validation: CvScores,
    /// The grid search that chose `c` (absent when `c` was given).
    pub c_selection: Option<CSelection>,
    /// Whether the final fit met the solver tolerance.
    pub converged: bool,
    /// The training runs.
    pub training_runs: Vec<TrainingRun>,
}

impl SoftnessModel {
    /// Refuse features of another layout: the set name and every name must
    /// match, in order.
    pub fn check_layout(&self, feature_set: &str, names: &[&str]) -> Result<(), AnalysisError> {
        if self.feature_set != feature_set {
            return Err(AnalysisError::FeatureMismatch(format!(
                "the model was trained on feature set `{}`, but the features given are `{feature_set}`",
                self.feature_set
            )));
        }
        if self.feature_names.len() != names.len() {
            return Err(AnalysisError::FeatureMismatch(format!(
                "the model has {} features, the data {}",
                self.feature_names.len(),
                names.len()
            )));
        }
        if let Some(k) = (0..names.len()).find(|&k| self.feature_names[k] != names[k]) {
            return Err(AnalysisError::FeatureMismatch(format!(
                "feature {k} is `{}` in the model but `{}` in the data",
                self.feature_names[k], names[k]
            )));
        }
        Ok(())
    }

    /// Number of features the model expects.
    pub fn n_features(&self) -> usize {
        self.weights.len()
    }

    /// Softness `S = w . z + b` of each row of the row-major raw (not
    /// standardised) feature matrix `x`; an error if one is not finite.
    pub fn softness(&self, x: &[f64]) -> Result<Vec<f64>, AnalysisError> {
        let d = self.n_features();
        if d == 0 || !x.len().is_multiple_of(d) {
            return Err(AnalysisError::FeatureMismatch(format!(
                "{} values are not rows of the model's {d} features",
                x.len()
            )));
        }
        let (mean, std) = (&self.standardizer.mean, &self.standardizer.std);
        let softness: Vec<f64> = x
            .chunks_exact(d)
            .map(|row| {
                row.iter()
                    .zip(mean.iter().zip(std))
                    .zip(&self.weights)
                    .map(|((&v, (&m, &s)), &w)| w * (v - m) / s)
                    .sum::<f64>()
                    + self.bias
            })
            .collect();
        // A NaN or infinite softness would fall out of every bin later, and
        // the analysis would then report too few samples for a reason it
        // cannot name.
        if let Some(i) = softness.iter().position(|s| !s.is_finite()) {
            return Err(AnalysisError::InvalidInput(format!(
                "the model gives a non-finite softness ({}) for sample {i}, features {:?}: \
                 its weights are too large for these data, or a feature is not finite",
                softness[i],
                &x[i * d..(i + 1) * d]
            )));
        }
        Ok(softness)
    }

    /// The model as pretty-printed JSON.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("a softness model always serialises")
    }

    /// Parse and check a model file's text.
    pub fn from_json(text: &str) -> Result<Self, AnalysisError> {
        let head: serde_json::Value = serde_json::from_str(text)
            .map_err(|e| AnalysisError::Model(format!("not JSON: {e}")))?;
        match head.get("format").and_then(|f| f.as_str()) {
            Some(MODEL_FORMAT) => {}
            Some(other) => {
                return Err(AnalysisError::Model(format!(
                    "format is `{other}`, expected `{MODEL_FORMAT}`"
                )))
            }
            None => {
                return Err(AnalysisError::Model(format!(
                    "no `format` field: not a {MODEL_FORMAT} file"
                )))
            }
        }
        let version = head.get("format_version").and_then(|v| v.as_u64());
        if version != Some(MODEL_FORMAT_VERSION as u64) {
            return Err(AnalysisError::Model(format!(
                "format_version {} is not {MODEL_FORMAT_VERSION}: written by another vmsoft version",
                version.map_or("(missing)".to_string(), |v| v.to_string())
            )));
        }
        let model: Self =
            serde_json::from_value(head).map_err(|e| AnalysisError::Model(e.to_string()))?;
        let d = model.weights.len();
        if d == 0
            || model.feature_names.len() != d
            || model.standardizer.mean.len() != d
            || model.standardizer.std.len() != d
        {
            return Err(AnalysisError::Model(format!(
                "inconsistent lengths: {} weights, {} names, {} means, {} deviations",
                d,
                model.feature_names.len(),
                model.standardizer.mean.len(),
                model.standardizer.std.len()
            )));
        }
        let finite = model
            .weights
            .iter()
            .chain(&model.standardizer.mean)
            .all(|v| v.is_finite())
            && model
                .standardizer
                .std
                .iter()
                .all(|s| s.is_finite() && *s > 0.0)
            && model.bias.is_finite();
        if !(model.c > 0.0 && model.c.is_finite()) {
            return Err(AnalysisError::Model(format!(
                "c must be a finite number > 0 (the SVM penalty), got {}",
                model.c
            )));
        }
        if !finite {
            return Err(AnalysisError::Model(
                "non-finite weights, means or deviations (or a deviation <= 0)".to_string(),
            ));
        }
        Ok(model)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::svm::{CvScores, Standardizer};

    /// A model of two features with `weights`, standardised by (0, 1).
    fn model(weights: Vec<f64>) -> SoftnessModel {
        SoftnessModel {
            format: "vmsoft-softness-model".into(),
            format_version: 1,
            vmsoft_version: String::new(),
            feature_set: "test".into(),
            feature_names: vec!["a".into(), "b".into()],
            standardizer: Standardizer {
                mean: vec![0.0; 2],
                std: vec![1.0; 2],
            },
            weights,
            bias: 0.5,
            c: 1.0,
            labels: LabelRule::T1 {
                positive_window: (4.0, 8.0),
                quiet_window: 160.0,
                min_lifetime: 0.0,
            },
            per_class: 1,
            seed: 0,
            cross_validation: CvScores {
                c: 1.0,
                folds: Vec::new(),
                accuracy: 0.0,
                accuracy_std: 0.0,
                balanced_accuracy: 0.0,
                balanced_accuracy_std: 0.0,
                recall_rearranging: 0.0,
                recall_rearranging_std: 0.0,
            },
            c_selection: None,
            converged: true,
            training_runs: Vec::new(),
        }
    }

    #[test]
    fn a_softness_that_overflows_is_an_error_naming_the_sample() {
        let x = [1.0, 2.0, 3.0, 4.0];
        assert_eq!(model(vec![1.0, -1.0]).softness(&x).unwrap(), [-0.5, -0.5]);
        let err = model(vec![1e308, 1e308])
            .softness(&x)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("non-finite softness (inf) for sample 0"),
            "{err}"
        );
        let mut nan = x;
        nan[3] = f64::NAN;
        let err = model(vec![1.0, 1.0])
            .softness(&nan)
            .unwrap_err()
            .to_string();
        assert!(err.contains("for sample 1"), "{err}");
    }

    #[test]
    fn a_model_file_with_a_key_this_build_does_not_know_is_refused_naming_it() {
        let good = model(vec![1.0, -1.0]).to_json();
        assert!(SoftnessModel::from_json(&good).is_ok());
        let mut value: serde_json::Value = serde_json::from_str(&good).unwrap();
        value["weigths"] = serde_json::json!([1.0, -1.0]);
        let err = SoftnessModel::from_json(&value.to_string())
            .unwrap_err()
            .to_string();
        assert!(err.contains("unknown field `weigths`"), "{err}");
        // Nested tables too: a misspelt window of the label rule.
        let mut value: serde_json::Value = serde_json::from_str(&good).unwrap();
        value["labels"]["quiet_windw"] = serde_json::json!(10.0);
        let err = SoftnessModel::from_json(&value.to_string())
            .unwrap_err()
            .to_string();
        assert!(err.contains("unknown field `quiet_windw`"), "{err}");
    }
}
