//! Records the git commit the crate is built from (`APLOMB_GIT_COMMIT`, for the regression
//! summaries) when the source is a git checkout and `git` is on the path; nothing otherwise.

use std::process::Command;

fn git(args: &[&str]) -> Option<String> {
    let out = Command::new("git").args(args).output().ok()?;
    let text = String::from_utf8(out.stdout).ok()?;
    (out.status.success() && !text.trim().is_empty()).then(|| text.trim().to_owned())
}

fn main() {
    println!("cargo:rerun-if-env-changed=APLOMB_GIT_COMMIT");
    if std::env::var_os("APLOMB_GIT_COMMIT").is_some() {
        // given by the packager (a source tarball has no .git)
        return;
    }
    let Some(commit) = git(&["rev-parse", "HEAD"]) else { return };
    println!("cargo:rustc-env=APLOMB_GIT_COMMIT={commit}");
    // build again when HEAD moves: HEAD itself, the branch it points to, packed refs
    for path in [git(&["rev-parse", "--git-path", "HEAD"]), git(&["rev-parse", "--git-path", "packed-refs"])]
        .into_iter()
        .flatten()
        .chain(git(&["symbolic-ref", "-q", "HEAD"]).and_then(|branch| git(&["rev-parse", "--git-path", &branch])))
        // a path that does not exist would make every build rerun this script
        .filter(|path| std::path::Path::new(path).exists())
    {
        println!("cargo:rerun-if-changed={path}");
    }
}
