//! Which frames a command plays or renders, and what each image is called.
//!
//! A timestep list is a comma list of timesteps and inclusive ranges (`0,3,10-20`; a single
//! timestep is the range `t-t`). Resolved against a dataset, every timestep must be one of its
//! frames (a range with a gap is refused, naming the missing timestep); listed twice, a frame
//! is played once, in the order first listed.

use data::dataset::Dataset;

use super::error::{PlayError, Result};

/// Inclusive timestep ranges from `0,3,10-20` (module docs).
pub fn parse_timesteps(spec: &str) -> Result<Vec<(u32, u32)>> {
    spec.split(',')
        .map(|item| {
            let item = item.trim();
            let (a, b) = item.split_once('-').unwrap_or((item, item));
            match (a.trim().parse::<u32>(), b.trim().parse::<u32>()) {
                (Ok(a), Ok(b)) if a <= b => Ok((a, b)),
                (Ok(first), Ok(last)) => Err(PlayError::BackwardsRange { item: item.to_string(), first, last }),
                _ => Err(PlayError::BadTimesteps(item.to_string())),
            }
        })
        .collect()
}

/// Frame indices of `ds` for `ranges`, in order, each once. Resolving while expanding stops at
/// the first missing timestep, so a huge range costs at most one step per frame.
pub fn resolve_frames(ds: &Dataset, ranges: &[(u32, u32)]) -> Result<Vec<usize>> {
    let mut seen = vec![false; ds.frames.len()];
    let mut out = Vec::new();
    for &(a, b) in ranges {
        for t in a..=b {
            let f = ds.frame_index(t)?;
            if !std::mem::replace(&mut seen[f], true) {
                out.push(f);
            }
        }
    }
    Ok(out)
}

/// `t{timestep:04}_{camera}.png`.
pub fn file_name(timestep: u32, camera: &str) -> String {
    format!("t{timestep:04}_{camera}.png")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timestep_lists_and_ranges() {
        assert_eq!(parse_timesteps("0,3,10-20").unwrap(), [(0, 0), (3, 3), (10, 20)]);
        assert_eq!(parse_timesteps(" 4 , 1 - 2").unwrap(), [(4, 4), (1, 2)]);
        assert!(parse_timesteps("3-1").unwrap_err().to_string().contains("backwards (write 1-3)"));
        for bad in ["", "a", "1,,2", "-3", "1-", "1-2-3"] {
            assert!(parse_timesteps(bad).unwrap_err().to_string().contains("neither a timestep"), "{bad:?}");
        }
    }

    #[test]
    fn file_names_sort_by_timestep() {
        assert_eq!(file_name(7, "cam_02"), "t0007_cam_02.png");
    }
}
