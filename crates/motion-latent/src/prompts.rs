//! Prompt tables: text prompt → embedding, for models conditioned on CLIP text (DART) or on a fixed label table.
//! The file is JSON, `{"format": "aha.prompts", "format_version": 1, "dim": D, "prompts": {"walk": [...], ...}}`,
//! as `tools/make_prompt_table.py` writes it. The empty prompt is always the zero vector (DART's
//! `force_empty_zero`), which also serves as the unconditional input of classifier-free guidance.

use crate::error::{MotionError, Result};
use std::collections::BTreeMap;
use std::path::Path;

#[derive(Clone, Debug, PartialEq)]
pub struct PromptTable {
    pub dim: usize,
    pub prompts: BTreeMap<String, Vec<f32>>,
}

impl PromptTable {
    pub fn read(path: &Path) -> Result<PromptTable> {
        let fail = |why: String| MotionError::file(path, why);
        let text = std::fs::read_to_string(path).map_err(|e| fail(e.to_string()))?;
        let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| fail(format!("not JSON: {e}")))?;
        if v["format"] != "aha.prompts" {
            return Err(fail("not an aha.prompts table (`format` must be \"aha.prompts\")".into()));
        }
        let version = v["format_version"].as_u64().unwrap_or(0);
        if version != 1 {
            return Err(fail(format!("prompt table version {version}; this program reads version 1")));
        }
        let dim =
            v["dim"].as_u64().filter(|&d| d > 0 && d <= 1 << 16).ok_or_else(|| fail("`dim` is missing or not valid".into()))? as usize;
        let map = v["prompts"].as_object().ok_or_else(|| fail("`prompts` is not an object".into()))?;
        let mut prompts = BTreeMap::new();
        for (k, e) in map {
            let vals: Option<Vec<f32>> = e.as_array().map(|a| a.iter().map(|x| x.as_f64().map(|f| f as f32)).collect()).unwrap_or(None);
            let vals = vals
                .filter(|v| v.len() == dim && v.iter().all(|x| x.is_finite()))
                .ok_or_else(|| fail(format!("prompt `{k}` is not {dim} finite numbers")))?;
            prompts.insert(k.clone(), vals);
        }
        Ok(PromptTable { dim, prompts })
    }

    /// Write the table as JSON (atomically).
    pub fn write(&self, path: &Path) -> Result<()> {
        let v = serde_json::json!({"format": "aha.prompts", "format_version": 1, "dim": self.dim, "prompts": self.prompts});
        let text = serde_json::to_string_pretty(&v).map_err(|e| MotionError::file(path, e))?;
        Ok(gs_core::write_text_atomically(path, &text)?)
    }

    /// The embedding of `prompt`; an unknown prompt is an error that lists the known ones.
    pub fn embedding(&self, prompt: &str) -> Result<Vec<f32>> {
        if prompt.is_empty() {
            return Ok(vec![0.0; self.dim]);
        }
        self.prompts.get(prompt).cloned().ok_or_else(|| {
            let known: Vec<String> = self.prompts.keys().map(|k| format!("`{k}`")).collect();
            MotionError::Invalid(format!("unknown prompt `{prompt}`; the table knows {}", known.join(", ")))
        })
    }
}

/// DART's rollout prompt syntax, `"walk*3,turn left*2"`: one text per primitive.
pub fn expand_script(script: &str) -> Result<Vec<String>> {
    let mut out = Vec::new();
    for part in script.split(',') {
        let part = part.trim();
        if part.is_empty() {
            continue;
        }
        let (text, count) = match part.rsplit_once('*') {
            Some((t, n)) => (
                t.trim(),
                n.trim().parse::<usize>().map_err(|_| MotionError::Invalid(format!("`{part}`: the count after * is not a number")))?,
            ),
            None => (part, 1),
        };
        if count == 0 || count > 10_000 {
            return Err(MotionError::Invalid(format!("`{part}`: between 1 and 10000 primitives")));
        }
        out.extend(std::iter::repeat_n(text.to_string(), count));
    }
    if out.is_empty() {
        return Err(MotionError::Invalid("the script names no primitives".into()));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scripts_expand_like_dart() {
        assert_eq!(expand_script("walk*2, turn left").unwrap(), vec!["walk", "walk", "turn left"]);
        assert!(expand_script("walk*x").is_err());
        assert!(expand_script(" , ").is_err());
    }

    #[test]
    fn table_reads_and_names_unknown_prompts() {
        let dir = std::env::temp_dir().join(format!("aha-prompts-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("p.json");
        std::fs::write(&p, r#"{"format":"aha.prompts","format_version":1,"dim":2,"prompts":{"walk":[1,2],"run":[3,4]}}"#).unwrap();
        let t = PromptTable::read(&p).unwrap();
        assert_eq!(t.embedding("walk").unwrap(), vec![1.0, 2.0]);
        assert_eq!(t.embedding("").unwrap(), vec![0.0, 0.0]);
        let e = t.embedding("jump").unwrap_err().to_string();
        assert!(e.contains("`jump`") && e.contains("`run`") && e.contains("`walk`"), "{e}");
        std::fs::write(&p, r#"{"format":"aha.prompts","format_version":1,"dim":3,"prompts":{"walk":[1,2]}}"#).unwrap();
        assert!(PromptTable::read(&p).unwrap_err().to_string().contains("not 3 finite numbers"));
        std::fs::write(&p, r#"{"format":"aha.prompts","format_version":2,"dim":2,"prompts":{}}"#).unwrap();
        assert!(PromptTable::read(&p).unwrap_err().to_string().contains("version 2"));
    }
}
