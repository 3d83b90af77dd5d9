//! Shards `K/N` of a batch, from the command line or from a batch engine's environment.

use serde::{Deserialize, Serialize};

/// Shard `index` of `count` (1-based): file `i` (0-based, in the batch's order) belongs to
/// the shard with `i mod count + 1 = index`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Shard {
    /// K, 1 ≤ K ≤ N.
    pub index: usize,
    /// N ≥ 1.
    pub count: usize,
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// Each variable pair a batch engine sets, in the order they are looked at: (index variable,
/// count variable, whether the index starts at 1, the engine).
const ENGINES: [(&str, &str, bool, &str); 4] = [
    ("JOB_COMPLETION_INDEX", "APLOMB_SHARD_COUNT", false, "Kubernetes Indexed Job"),
    ("CI_NODE_INDEX", "CI_NODE_TOTAL", true, "GitLab CI parallel job"),
    ("CIRCLE_NODE_INDEX", "CIRCLE_NODE_TOTAL", false, "CircleCI parallel job"),
    ("BUILDKITE_PARALLEL_JOB", "BUILDKITE_PARALLEL_JOB_COUNT", false, "Buildkite parallel job"),
];

impl Shard {
    /// The whole batch, 1/1.
    pub const WHOLE: Shard = Shard { index: 1, count: 1 };

    /// Reads `K/N`.
    pub fn parse(text: &str) -> Result<Self, String> {
        let (k, n) = text.trim().split_once('/').ok_or_else(|| format!("expected K/N, found `{text}`"))?;
        let (index, count): (usize, usize) = (
            k.trim().parse().map_err(|_| format!("expected K/N with whole numbers, found `{text}`"))?,
            n.trim().parse().map_err(|_| format!("expected K/N with whole numbers, found `{text}`"))?,
        );
        Self::new(index, count).map_err(|e| format!("`{text}`: {e}"))
    }

    fn new(index: usize, count: usize) -> Result<Self, String> {
        if count == 0 || index == 0 || index > count {
            return Err(format!("expected 1 ≤ K ≤ N, found {index}/{count}"));
        }
        Ok(Self { index, count })
    }

    /// Whether file `i` (0-based) of the batch belongs to this shard.
    pub fn holds(&self, i: usize) -> bool {
        i % self.count == self.index - 1
    }

    /// The shard given by the environment (`var` looks a variable up), with the variables it
    /// came from; `None` when none is set. Looked at in this order:
    ///
    /// 1. `APLOMB_SHARD=K/N`;
    /// 2. a Kubernetes Indexed Job: `JOB_COMPLETION_INDEX` (0-based) with `APLOMB_SHARD_COUNT`
    ///    (the Job's `completions`, which Kubernetes does not put in the environment);
    /// 3. a Slurm job array: `SLURM_ARRAY_TASK_ID` within `SLURM_ARRAY_TASK_MIN`,
    ///    `SLURM_ARRAY_TASK_MAX` and `SLURM_ARRAY_TASK_STEP` (1 when unset), or with only
    ///    `SLURM_ARRAY_TASK_COUNT`, ids from 0; a sparse array (`--array=1,4,9`) is refused;
    /// 4. GitLab's `CI_NODE_INDEX` (1-based) and `CI_NODE_TOTAL`, CircleCI's
    ///    `CIRCLE_NODE_INDEX` and `CIRCLE_NODE_TOTAL`, Buildkite's `BUILDKITE_PARALLEL_JOB` and
    ///    `BUILDKITE_PARALLEL_JOB_COUNT` (0-based).
    ///
    /// A value that is not a number, or an index outside the count, is an error naming the
    /// variables.
    pub fn from_env(var: impl Fn(&str) -> Option<String>) -> Result<Option<(Self, String)>, String> {
        let number = |name: &str| -> Result<Option<usize>, String> {
            match var(name) {
                None => Ok(None),
                Some(v) if v.trim().is_empty() => Ok(None),
                Some(v) => v.trim().parse().map(Some).map_err(|_| format!("{name}={v}: expected a whole number")),
            }
        };
        if let Some(text) = var("APLOMB_SHARD").filter(|v| !v.trim().is_empty()) {
            return Self::parse(&text)
                .map(|s| Some((s, format!("APLOMB_SHARD={text}"))))
                .map_err(|e| format!("APLOMB_SHARD: {e}"));
        }
        let (index_var, count_var, one_based, engine) = ENGINES[0];
        if let Some(index) = number(index_var)? {
            return Self::indexed(index, number(count_var)?, index_var, count_var, one_based, engine).map(Some);
        }
        if let Some(id) = number("SLURM_ARRAY_TASK_ID")? {
            return Self::slurm(id, &number).map(Some);
        }
        for (index_var, count_var, one_based, engine) in &ENGINES[1..] {
            if let Some(index) = number(index_var)? {
                return Self::indexed(index, number(count_var)?, index_var, count_var, *one_based, engine).map(Some);
            }
        }
        Ok(None)
    }

    fn indexed(
        index: usize,
        count: Option<usize>,
        index_var: &str,
        count_var: &str,
        one_based: bool,
        engine: &str,
    ) -> Result<(Self, String), String> {
        let Some(count) = count else {
            return Err(format!(
                "{index_var}={index} is set ({engine}) but {count_var} is not: set it to the number of shards"
            ));
        };
        let k = if one_based { index } else { index + 1 };
        let shard =
            Self::new(k, count).map_err(|e| format!("{index_var}={index}, {count_var}={count} ({engine}): {e}"))?;
        Ok((shard, format!("{index_var}={index}, {count_var}={count}")))
    }

    fn slurm(id: usize, number: &dyn Fn(&str) -> Result<Option<usize>, String>) -> Result<(Self, String), String> {
        let (min, max, step, count) = (
            number("SLURM_ARRAY_TASK_MIN")?,
            number("SLURM_ARRAY_TASK_MAX")?,
            number("SLURM_ARRAY_TASK_STEP")?.unwrap_or(1).max(1),
            number("SLURM_ARRAY_TASK_COUNT")?,
        );
        let fail = |why: String| Err(format!("SLURM_ARRAY_TASK_ID={id}: {why}; set APLOMB_SHARD=K/N instead"));
        let (k, n, from) = match (min, max, count) {
            (Some(min), Some(max), _) if max >= min && id >= min && (id - min).is_multiple_of(step) => {
                let n = (max - min) / step + 1;
                if count.is_some_and(|c| c != n) {
                    return fail(format!(
                        "a sparse array ({} tasks between {min} and {max} in steps of {step})",
                        count.unwrap_or(0)
                    ));
                }
                ((id - min) / step + 1, n, format!("SLURM_ARRAY_TASK_MIN={min}, SLURM_ARRAY_TASK_MAX={max}"))
            }
            (Some(min), Some(max), _) => return fail(format!("not in {min}..={max} in steps of {step}")),
            (None, None, Some(count)) => (id + 1, count, format!("SLURM_ARRAY_TASK_COUNT={count}")),
            _ => return fail("neither SLURM_ARRAY_TASK_MIN and _MAX nor SLURM_ARRAY_TASK_COUNT is set".into()),
        };
        let shard = Self::new(k, n).map_err(|e| format!("SLURM_ARRAY_TASK_ID={id}, {from}: {e}"))?;
        Ok((shard, format!("SLURM_ARRAY_TASK_ID={id}, {from}")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn env<'a>(pairs: &'a [(&'a str, &'a str)]) -> impl Fn(&str) -> Option<String> + 'a {
        move |name| pairs.iter().find(|(n, _)| *n == name).map(|(_, v)| v.to_string())
    }

    fn shard(pairs: &[(&str, &str)]) -> Result<Option<String>, String> {
        Shard::from_env(env(pairs)).map(|s| s.map(|(s, _)| s.to_string()))
    }

    #[test]
    fn shards_parse_and_hold_every_nth_file() {
        assert_eq!(Shard::parse("2/3").unwrap(), Shard { index: 2, count: 3 });
        for bad in ["0/3", "4/3", "1/0", "x/2", "3"] {
            assert!(Shard::parse(bad).is_err(), "{bad}");
        }
        let s = Shard { index: 2, count: 3 };
        assert_eq!((0..7).filter(|&i| s.holds(i)).collect::<Vec<_>>(), [1, 4]);
    }

    #[test]
    fn the_environment_gives_the_shard_of_each_batch_engine() {
        assert_eq!(shard(&[]), Ok(None));
        assert_eq!(shard(&[("APLOMB_SHARD", "3/4"), ("SLURM_ARRAY_TASK_ID", "0")]), Ok(Some("3/4".into())));
        assert_eq!(shard(&[("JOB_COMPLETION_INDEX", "0"), ("APLOMB_SHARD_COUNT", "4")]), Ok(Some("1/4".into())));
        assert!(shard(&[("JOB_COMPLETION_INDEX", "2")]).unwrap_err().contains("APLOMB_SHARD_COUNT is not"));
        assert!(shard(&[("JOB_COMPLETION_INDEX", "4"), ("APLOMB_SHARD_COUNT", "4")]).is_err());
        // sbatch --array=1-8
        let slurm = [
            ("SLURM_ARRAY_TASK_ID", "8"),
            ("SLURM_ARRAY_TASK_MIN", "1"),
            ("SLURM_ARRAY_TASK_MAX", "8"),
            ("SLURM_ARRAY_TASK_COUNT", "8"),
        ];
        assert_eq!(shard(&slurm), Ok(Some("8/8".into())));
        // sbatch --array=0-6:2 → ids 0, 2, 4, 6
        let stepped = [
            ("SLURM_ARRAY_TASK_ID", "4"),
            ("SLURM_ARRAY_TASK_MIN", "0"),
            ("SLURM_ARRAY_TASK_MAX", "6"),
            ("SLURM_ARRAY_TASK_STEP", "2"),
        ];
        assert_eq!(shard(&stepped), Ok(Some("3/4".into())));
        assert_eq!(shard(&[("SLURM_ARRAY_TASK_ID", "2"), ("SLURM_ARRAY_TASK_COUNT", "3")]), Ok(Some("3/3".into())));
        // sbatch --array=1,4,9
        let sparse = [
            ("SLURM_ARRAY_TASK_ID", "4"),
            ("SLURM_ARRAY_TASK_MIN", "1"),
            ("SLURM_ARRAY_TASK_MAX", "9"),
            ("SLURM_ARRAY_TASK_COUNT", "3"),
        ];
        assert!(shard(&sparse).unwrap_err().contains("sparse"), "{:?}", shard(&sparse));
        assert_eq!(shard(&[("CI_NODE_INDEX", "2"), ("CI_NODE_TOTAL", "2")]), Ok(Some("2/2".into())));
        assert_eq!(shard(&[("CIRCLE_NODE_INDEX", "0"), ("CIRCLE_NODE_TOTAL", "1")]), Ok(Some("1/1".into())));
        assert_eq!(
            shard(&[("BUILDKITE_PARALLEL_JOB", "1"), ("BUILDKITE_PARALLEL_JOB_COUNT", "3")]),
            Ok(Some("2/3".into()))
        );
        let bad = shard(&[("CI_NODE_INDEX", "two"), ("CI_NODE_TOTAL", "2")]).unwrap_err();
        assert!(bad.contains("CI_NODE_INDEX=two"), "{bad}");
        let (_, from) = Shard::from_env(env(&slurm)).unwrap().unwrap();
        assert_eq!(from, "SLURM_ARRAY_TASK_ID=8, SLURM_ARRAY_TASK_MIN=1, SLURM_ARRAY_TASK_MAX=8");
    }
}
