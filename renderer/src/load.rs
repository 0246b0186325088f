//! Finding a scene by name: a TOML file, or a built-in scene, parsed and optionally built.

use crate::accel::BvhKind;
use crate::scene::Scene;
use crate::spec::SceneSpec;
use anyhow::{Context, Result};
use std::path::{Path, PathBuf};

/// Where a scene came from.
#[derive(Clone, Debug)]
pub struct Loaded {
    pub spec: SceneSpec,
    pub name: String,
    pub base_dir: PathBuf,
}

/// Loads `arg`: a path to a TOML file if such a file exists or `arg` ends in `.toml`, else a
/// built-in name.
pub fn load(arg: &str) -> Result<Loaded> {
    let path = Path::new(arg);
    if path.exists() || arg.ends_with(".toml") {
        let text = std::fs::read_to_string(path).with_context(|| format!("cannot read scene file {arg}"))?;
        let spec = crate::spec::parse(&text, arg)?;
        let name = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "scene".into());
        let base_dir = path.parent().map(Path::to_path_buf).unwrap_or_default();
        return Ok(Loaded { spec, name, base_dir });
    }
    match crate::builtins::builtin(arg) {
        Some(text) => {
            let spec = crate::spec::parse(&text, &format!("builtin:{arg}"))?;
            Ok(Loaded { spec, name: arg.to_string(), base_dir: PathBuf::from(".") })
        }
        None => anyhow::bail!(
            "`{arg}` is neither a scene file nor a built-in scene; built-ins: {}",
            crate::builtins::BUILTIN_NAMES.join(", ")
        ),
    }
}

/// Loads and builds in one step (convenience for tests and tools).
pub fn build(arg: &str) -> Result<Scene> {
    let l = load(arg)?;
    Ok(Scene::build(&l.spec, &l.name, &l.base_dir)?)
}

/// [`build`] with a choice of BVH builder.
pub fn build_with(arg: &str, kind: BvhKind) -> Result<Scene> {
    let l = load(arg)?;
    Ok(Scene::build_with(&l.spec, &l.name, &l.base_dir, kind)?)
}
