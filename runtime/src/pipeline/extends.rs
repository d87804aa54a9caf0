//! Pipeline files that extend another: `"extends"` names a base file, `"set"` the
//! assignments applied to it (as `--set` applies them), and the file's other keys replace
//! the base's. `pipelines/raytracer.json` is `pathtracer.json` this way.

use super::apply_override;
use crate::error::{Error, Result};
use serde_json::Value;
use std::path::Path;

/// How many `extends` a pipeline file may chain: more is taken for a cycle.
const MAX_EXTENDS: usize = 8;

/// Reads a pipeline file as JSON, with its `extends` resolved: a file that names another
/// pipeline file in `"extends"` (relative to its own folder) is that pipeline, with the
/// assignments of its `"set"` array applied as `--set` applies them, and its other top-level
/// keys (such as `description`) replacing the base's.
pub fn read_pipeline_json(path: &Path) -> Result<Value> {
    read_extended(path, 0)
}

fn read_extended(path: &Path, depth: usize) -> Result<Value> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| Error::io(path, format!("cannot read pipeline: {e}")))?;
    let mut value: Value = serde_json::from_str(&text)
        .map_err(|e| Error::pipeline(path, "", format!("not valid JSON: {e}")))?;
    let Some(object) = value.as_object_mut() else {
        return Ok(value);
    };
    let Some(base) = object.remove("extends") else {
        return Ok(value);
    };
    let base = base
        .as_str()
        .ok_or_else(|| Error::pipeline(path, "extends", "must be the path of a pipeline file"))?;
    if depth >= MAX_EXTENDS {
        return Err(Error::pipeline(
            path,
            "extends",
            format!("more than {MAX_EXTENDS} files extend each other: is there a cycle?"),
        ));
    }
    let base_path = path.parent().unwrap_or(Path::new("")).join(base);
    let mut merged = read_extended(&base_path, depth + 1)?;
    let sets = match object.remove("set") {
        None => Vec::new(),
        Some(Value::Array(items)) => items,
        Some(_) => {
            return Err(Error::pipeline(
                path,
                "set",
                "must be an array of \"key.path=value\" strings",
            ))
        }
    };
    for (i, s) in sets.iter().enumerate() {
        let at = format!("set[{i}]");
        let s = s
            .as_str()
            .ok_or_else(|| Error::pipeline(path, &at, "must be a \"key.path=value\" string"))?;
        apply_override(&mut merged, s).map_err(|m| Error::pipeline(path, &at, m))?;
    }
    if let Value::Object(target) = &mut merged {
        for (key, v) in std::mem::take(object) {
            target.insert(key, v);
        }
    }
    Ok(merged)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pipeline_that_extends_another_is_it_with_its_assignments() {
        let dir = std::env::temp_dir().join(format!("outcore-extends-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let base = serde_json::json!({
            "description": "base",
            "kernels": [{"name": "a", "plugin": "p", "config": {"x": 1}}, {"name": "b", "plugin": "q"}],
            "edges": [{"from": "a.out", "to": "b"}]
        });
        std::fs::write(dir.join("base.json"), base.to_string()).unwrap();
        let variant = serde_json::json!({
            "description": "variant", "extends": "base.json",
            "set": ["kernels.a.config.x=2", "kernels.b.config.y=true"]
        });
        std::fs::write(dir.join("variant.json"), variant.to_string()).unwrap();
        let v = read_pipeline_json(&dir.join("variant.json")).unwrap();
        assert_eq!(v["description"], "variant");
        assert_eq!(v["kernels"][0]["config"]["x"], 2);
        assert_eq!(v["kernels"][1]["config"]["y"], true);
        assert_eq!(v["edges"], base["edges"]);
        assert!(v.get("extends").is_none() && v.get("set").is_none());

        std::fs::write(dir.join("loop.json"), r#"{"extends": "loop.json"}"#).unwrap();
        let e = read_pipeline_json(&dir.join("loop.json"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("loop.json") && e.contains("cycle"), "{e}");
        std::fs::write(
            dir.join("bad.json"),
            r#"{"extends": "base.json", "set": ["kernels.zz.config.x=1"]}"#,
        )
        .unwrap();
        let e = read_pipeline_json(&dir.join("bad.json"))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("bad.json") && e.contains("set[0]") && e.contains("zz"),
            "{e}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
