//! Timing statistics that never allocate: fixed log-spaced histograms in microseconds.

/// Bin edges grow by 2^(1/8) from 1 us: about 9% resolution, up to about 17 s.
const BINS: usize = 200;

#[derive(Debug, Clone, Copy)]
pub struct Histogram {
    counts: [u64; BINS],
    total: u64,
    max_us: f64,
}

impl Default for Histogram {
    fn default() -> Self {
        Self {
            counts: [0; BINS],
            total: 0,
            max_us: 0.0,
        }
    }
}

fn bin(us: f64) -> usize {
    if us <= 1.0 {
        0
    } else {
        ((us.log2() * 8.0) as usize + 1).min(BINS - 1)
    }
}

/// The upper edge of a bin, us.
fn edge(i: usize) -> f64 {
    if i == 0 {
        1.0
    } else {
        2f64.powf(i as f64 / 8.0)
    }
}

impl Histogram {
    pub fn record(&mut self, us: f64) {
        let us = if us.is_finite() { us.max(0.0) } else { 0.0 };
        self.counts[bin(us)] += 1;
        self.total += 1;
        self.max_us = self.max_us.max(us);
    }

    /// Adds another histogram's counts to this one.
    pub fn merge(&mut self, other: &Histogram) {
        for (a, b) in self.counts.iter_mut().zip(other.counts.iter()) {
            *a += b;
        }
        self.total += other.total;
        self.max_us = self.max_us.max(other.max_us);
    }

    pub fn count(&self) -> u64 {
        self.total
    }

    /// The q-quantile (0..=1), as the upper edge of its bin (never above the max seen).
    pub fn quantile(&self, q: f64) -> f64 {
        if self.total == 0 {
            return 0.0;
        }
        let rank = ((self.total as f64 * q).ceil() as u64).max(1);
        let mut seen = 0;
        for (i, c) in self.counts.iter().enumerate() {
            seen += c;
            if seen >= rank {
                return edge(i).min(self.max_us);
            }
        }
        self.max_us
    }

    pub fn max(&self) -> f64 {
        self.max_us
    }

    /// {p50, p99, max} as the diagnostics route shows it.
    pub fn summary(&self) -> Summary {
        Summary {
            p50: self.quantile(0.5),
            p99: self.quantile(0.99),
            max: self.max_us,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, utoipa::ToSchema)]
pub struct Summary {
    pub p50: f64,
    pub p99: f64,
    pub max: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_are_within_a_bin() {
        let mut h = Histogram::default();
        for i in 1..=1000 {
            h.record(f64::from(i));
        }
        assert!((h.quantile(0.5) / 500.0 - 1.0).abs() < 0.1, "{}", h.quantile(0.5));
        assert!((h.quantile(0.99) / 990.0 - 1.0).abs() < 0.1);
        assert_eq!(h.max(), 1000.0);
        assert_eq!(h.count(), 1000);
        h.record(f64::NAN);
        assert_eq!(h.count(), 1001);
    }
}
