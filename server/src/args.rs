//! Parsers for the command line's numbers, shared by `cli/` and the benches of `lab/`: a finite
//! number, or exactly N of them comma-separated, each refused with a one-line reason.

/// Parses a comma-separated list of exactly N finite numbers.
pub fn parse_floats<const N: usize>(text: &str) -> Result<[f64; N], String> {
    let values: Vec<f64> = text
        .split(',')
        .map(|s| {
            s.trim()
                .parse::<f64>()
                .map_err(|_| format!("{:?} is not a number", s.trim()))
        })
        .collect::<Result<_, _>>()?;
    let array: [f64; N] = values
        .try_into()
        .map_err(|v: Vec<f64>| format!("expected {N} comma-separated numbers, got {}", v.len()))?;
    if let Some(bad) = array.iter().find(|v| !v.is_finite()) {
        return Err(format!("{bad} is not a finite number"));
    }
    Ok(array)
}

/// Parses one finite number.
pub fn parse_finite(text: &str) -> Result<f64, String> {
    parse_floats::<1>(text).map(|[v]| v)
}
