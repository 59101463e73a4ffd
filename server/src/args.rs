//! Parsers for the command line's numbers, shared by `cli/` and the benches of `lab/`: a finite
//! number, or exactly N of them comma-separated, each refused with a one-line reason.

/// Why a command-line number was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ArgError {
    #[error("{0:?} is not a number")]
    NotANumber(String),
    #[error("expected {expected} comma-separated numbers, got {got}")]
    Count { expected: usize, got: usize },
    #[error("{0} is not a finite number")]
    NotFinite(f64),
}

/// Parses a comma-separated list of exactly N finite numbers.
pub fn parse_floats<const N: usize>(text: &str) -> Result<[f64; N], ArgError> {
    let values: Vec<f64> = text
        .split(',')
        .map(|s| {
            s.trim()
                .parse::<f64>()
                .map_err(|_| ArgError::NotANumber(s.trim().to_string()))
        })
        .collect::<Result<_, _>>()?;
    let array: [f64; N] = values.try_into().map_err(|v: Vec<f64>| ArgError::Count {
        expected: N,
        got: v.len(),
    })?;
    if let Some(bad) = array.iter().find(|v| !v.is_finite()) {
        return Err(ArgError::NotFinite(*bad));
    }
    Ok(array)
}

/// Parses one finite number.
pub fn parse_finite(text: &str) -> Result<f64, ArgError> {
    parse_floats::<1>(text).map(|[v]| v)
}
