//! The values of a sweep file's fields: a parameter's list, range or distribution, the seeds, the paths.

use millpose_core::limits::shown;

use super::{MAX_SWEEP_JOBS, Seeds, Spec};

/// A field's path must be dotted field names, and not the seed's (which `seeds` gives).
pub(super) fn check_path(path: &str) -> Result<(), String> {
    if path == "seed" {
        return Err("the seed is swept with `seeds`, not as a parameter".into());
    }
    if path.split('.').any(|p| p.is_empty() || !p.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')) {
        return Err("is not a dotted path of field names (like errors.camera_to_base_mm)".into());
    }
    Ok(())
}

pub(super) fn parse_spec(path: &str, value: &toml::Value) -> Result<Spec, String> {
    check_path(path)?;
    let number = |v: &toml::Value, what: &str| -> Result<f64, String> {
        let x = match v {
            toml::Value::Float(x) => *x,
            toml::Value::Integer(i) => *i as f64,
            other => return Err(format!("{what} must be a number, not {other}")),
        };
        if x.is_finite() { Ok(x) } else { Err(format!("{what} must be finite, not {x}")) }
    };
    match value {
        toml::Value::Array(values) => {
            if values.is_empty() {
                return Err("the list of values is empty".into());
            }
            if values.iter().any(toml::Value::is_table) {
                return Err("a list of values holds a table: give the values themselves".into());
            }
            Ok(Spec::Values(values.clone()))
        }
        toml::Value::Table(t) => {
            let keys: Vec<&str> = t.keys().map(String::as_str).collect();
            match keys.as_slice() {
                ["from", "steps", "to"] => {
                    let (from, to) = (number(&t["from"], "from")?, number(&t["to"], "to")?);
                    let steps = match &t["steps"] {
                        toml::Value::Integer(n) if *n >= 2 && *n as usize <= MAX_SWEEP_JOBS => *n as usize,
                        other => {
                            return Err(format!("steps must be a whole number of at least 2, not {other}"));
                        }
                    };
                    // Whole numbers where both ends and the step are (and nothing overflows).
                    let step = match (&t["from"], &t["to"]) {
                        (toml::Value::Integer(a), toml::Value::Integer(b)) => b
                            .checked_sub(*a)
                            .filter(|span| span % (steps as i64 - 1) == 0)
                            .map(|span| (*a, span / (steps as i64 - 1))),
                        _ => None,
                    };
                    let values = (0..steps)
                        .map(|k| match step {
                            Some((a, step)) => toml::Value::Integer(a + step * k as i64),
                            None => toml::Value::Float(from + (to - from) * k as f64 / (steps - 1) as f64),
                        })
                        .collect();
                    Ok(Spec::Values(values))
                }
                ["uniform"] | ["log_uniform"] => {
                    let pair = match &t[keys[0]] {
                        toml::Value::Array(a) if a.len() == 2 => {
                            (number(&a[0], "the lower end")?, number(&a[1], "the upper end")?)
                        }
                        other => return Err(format!("{} must be [low, high], not {other}", keys[0])),
                    };
                    if pair.0 > pair.1 {
                        return Err(format!(
                            "{} = [{}, {}]: the lower end is above the upper",
                            keys[0], pair.0, pair.1
                        ));
                    }
                    if keys[0] == "uniform" {
                        Ok(Spec::Uniform(pair.0, pair.1))
                    } else if pair.0 > 0.0 {
                        Ok(Spec::LogUniform(pair.0, pair.1))
                    } else {
                        Err(format!("log_uniform = [{}, {}] needs both ends above 0", pair.0, pair.1))
                    }
                }
                _ => Err(format!(
                    "a table must be a range {{ from, to, steps }} or a distribution {{ uniform = [a, b] }} or {{ log_uniform = [a, b] }}; it has {}",
                    if keys.is_empty() { "no keys".to_string() } else { keys.join(", ") }
                )),
            }
        }
        other => Err(format!(
            "{other} is one value: give a list ([{other}]), a range {{ from, to, steps }} or a distribution (or set the field in the scenario)"
        )),
    }
}

/// No parameter's path may lie inside another's (`errors` and `errors.x` would overwrite each other).
pub(super) fn check_paths(paths: &[&str]) -> Result<(), String> {
    for a in paths {
        for b in paths {
            if b.len() > a.len() && b.starts_with(a) && b[a.len()..].starts_with('.') {
                return Err(format!("{} lies inside {}: sweep one or the other", shown(b), shown(a)));
            }
        }
    }
    Ok(())
}

pub(super) fn parse_seeds(value: &toml::Value) -> Result<Seeds, String> {
    let seed = |v: &toml::Value| match v {
        toml::Value::Integer(i) if *i >= 0 => Ok(*i as u64),
        other => Err(format!("a seed must be a whole number of at least 0, not {other}")),
    };
    match value {
        toml::Value::String(s) if s == "per-job" => Ok(Seeds::PerJob),
        toml::Value::Array(list) if !list.is_empty() => {
            let seeds = list.iter().map(seed).collect::<Result<Vec<_>, _>>()?;
            if let Some(twice) =
                seeds.iter().enumerate().find_map(|(i, s)| seeds[..i].contains(s).then_some(s))
            {
                return Err(format!("names {twice} twice"));
            }
            Ok(Seeds::List(seeds))
        }
        toml::Value::Table(t) if t.len() == 2 && t.contains_key("first") && t.contains_key("count") => {
            let first = seed(&t["first"])?;
            let count = match &t["count"] {
                toml::Value::Integer(n) if *n >= 1 && *n as usize <= MAX_SWEEP_JOBS => *n as u64,
                other => {
                    return Err(format!(
                        "count must be a whole number from 1 to {MAX_SWEEP_JOBS}, not {other}"
                    ));
                }
            };
            let last = first.checked_add(count - 1).ok_or("first + count overflows")?;
            Ok(Seeds::List((first..=last).collect()))
        }
        other => Err(format!(
            "{} is not a list of seeds ([1, 2, 3]), {{ first = 1, count = 3 }} or \"per-job\"",
            shown(&other.to_string())
        )),
    }
}
