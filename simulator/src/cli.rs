//! Argument helpers shared by the subcommands.

use anyhow::{Context, bail};
use bcsdf::params::PARAM_SPECS;
use bcsdf::{FiberParams, Rgb};

/// A preset with `name=value` overrides (comma separated), e.g. `kappa=0.5,sigma_ca=0.2`.
/// `sigma_ca` takes one value (grey) or three separated by `/` (RGB). Validated.
pub fn fiber_params(preset: &str, overrides: Option<&str>) -> anyhow::Result<FiberParams> {
    let mut p = FiberParams::preset(preset)?;
    for item in overrides.unwrap_or("").split(',').map(str::trim).filter(|s| !s.is_empty()) {
        let (name, value) = item.split_once('=').with_context(|| format!("fiber override `{item}` is not name=value"))?;
        let parse = |v: &str| -> anyhow::Result<f64> {
            v.trim().parse::<f64>().with_context(|| format!("fiber override `{name}`: `{v}` is not a number"))
        };
        match name.trim() {
            "kappa" => p.kappa = parse(value)?,
            "eta" => p.eta = parse(value)?,
            "alpha" => p.alpha = parse(value)?,
            "beta_m" => p.beta_m = parse(value)?,
            "beta_n" => p.beta_n = parse(value)?,
            "sigma_ca" => {
                let v: Vec<f64> = value.split('/').map(parse).collect::<anyhow::Result<_>>()?;
                p.sigma_ca = match v.as_slice() {
                    [g] => Rgb::splat(*g),
                    [r, g, b] => Rgb::new(*r, *g, *b),
                    _ => bail!("fiber override `sigma_ca` takes one value or three (r/g/b), got {}", v.len()),
                };
            }
            "sigma_ma" => p.sigma_ma = parse(value)?,
            "sigma_ms" => p.sigma_ms = parse(value)?,
            "g" => p.g = parse(value)?,
            "layers" => p.layers = parse(value)?,
            other => bail!(
                "unknown fiber parameter `{other}`; known: {}",
                PARAM_SPECS.iter().map(|s| s.name).collect::<Vec<_>>().join(", ")
            ),
        }
    }
    p.validate()?;
    Ok(p)
}

/// JSON object of a parameter set (for file metadata).
pub fn fiber_json(p: &FiberParams) -> serde_json::Value {
    serde_json::json!({
        "kappa": p.kappa, "eta": p.eta, "alpha": p.alpha, "beta_m": p.beta_m, "beta_n": p.beta_n,
        "sigma_ca": p.sigma_ca.0, "sigma_ma": p.sigma_ma, "sigma_ms": p.sigma_ms, "g": p.g, "layers": p.layers,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overrides_and_their_errors() {
        let p = fiber_params("red-fox", Some("kappa=0.5, sigma_ca=0.1/0.2/0.3")).unwrap();
        assert_eq!((p.kappa, p.sigma_ca), (0.5, Rgb::new(0.1, 0.2, 0.3)));
        let e = |s: &str| fiber_params("red-fox", Some(s)).unwrap_err().to_string();
        assert_eq!(e("kappa"), "fiber override `kappa` is not name=value");
        assert_eq!(e("eta=x"), "fiber override `eta`: `x` is not a number");
        assert!(e("fur=1").starts_with("unknown fiber parameter `fur`; known: kappa, eta"));
        assert!(e("eta=0.5").starts_with("fiber parameter `eta` = 0.5 is outside its valid range"));
        assert!(fiber_params("wolf", None).unwrap_err().to_string().starts_with("unknown fiber preset `wolf`"));
    }
}
