//! The documentation's links resolve in a fresh clone: every relative link and image in the
//! repository's Markdown files (README.md, docs/, the crates' READMEs) names a file or folder of
//! the repository, never one beside or above it, and every `#anchor` names a heading of the file
//! it points into (GitHub's heading slugs). Links to other places must be `http(s):` or `mailto:`.
//! Fenced code blocks and inline code are not Markdown, so nothing inside them is checked.

use std::collections::HashSet;
use std::fs;
use std::path::{Component, Path, PathBuf};

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("tests/ lives one level below the root").to_path_buf()
}

/// Every `.md` file below `dir`, skipping hidden folders and build output.
fn markdown_files(dir: &Path, out: &mut Vec<PathBuf>) {
    let mut entries: Vec<_> = fs::read_dir(dir).expect("readable folder").map(|e| e.expect("entry").path()).collect();
    entries.sort();
    for path in entries {
        let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
        if path.is_dir() {
            if !name.starts_with('.') && name != "target" {
                markdown_files(&path, out);
            }
        } else if name.ends_with(".md") {
            out.push(path);
        }
    }
}

/// The lines that are Markdown prose: fenced code blocks blanked, inline code spans removed.
fn prose_lines(text: &str) -> Vec<String> {
    let mut fenced = false;
    text.lines()
        .map(|line| {
            let trimmed = line.trim_start();
            if trimmed.starts_with("```") || trimmed.starts_with("~~~") {
                fenced = !fenced;
                return String::new();
            }
            if fenced {
                return String::new();
            }
            line.split('`').step_by(2).collect()
        })
        .collect()
}

/// GitHub's anchor for a heading: lowercase, punctuation dropped but `-` and `_`, spaces as `-`.
fn slug(heading: &str) -> String {
    heading
        .chars()
        .flat_map(char::to_lowercase)
        .filter_map(|c| match c {
            ' ' => Some('-'),
            c if c.is_alphanumeric() || c == '-' || c == '_' => Some(c),
            _ => None,
        })
        .collect()
}

/// The anchors of a Markdown text's ATX headings, with GitHub's `-1`, `-2` for repeats. Inline
/// code keeps its text in a heading's anchor, so headings are read before code is stripped.
fn anchors(text: &str) -> HashSet<String> {
    let mut fenced = false;
    let mut seen = HashSet::new();
    for line in text.lines() {
        let trimmed = line.trim_start();
        if trimmed.starts_with("```") || trimmed.starts_with("~~~") {
            fenced = !fenced;
            continue;
        }
        let hashes = trimmed.chars().take_while(|&c| c == '#').count();
        if fenced || hashes == 0 || hashes > 6 || !trimmed[hashes..].starts_with(' ') {
            continue;
        }
        let base = slug(trimmed[hashes..].trim().trim_end_matches('#').trim());
        let mut anchor = base.clone();
        let mut n = 0;
        while !seen.insert(anchor.clone()) {
            n += 1;
            anchor = format!("{base}-{n}");
        }
    }
    seen
}

/// The link targets of one prose line: what follows `](` up to `)` or a space (a title).
fn targets(line: &str) -> Vec<&str> {
    line.match_indices("](")
        .filter_map(|(at, _)| {
            let rest = &line[at + 2..];
            let end = rest.find([')', ' '])?;
            Some(&rest[..end])
        })
        .collect()
}

/// `base` joined with `relative`, `..` resolved by name; `None` when it climbs above `root`.
fn resolve(root: &Path, base: &Path, relative: &str) -> Option<PathBuf> {
    let mut path = base.strip_prefix(root).ok()?.to_path_buf();
    for part in Path::new(relative).components() {
        match part {
            Component::Normal(name) => path.push(name),
            Component::ParentDir => {
                if !path.pop() {
                    return None;
                }
            }
            Component::CurDir => {}
            Component::RootDir | Component::Prefix(_) => return None,
        }
    }
    Some(root.join(path))
}

/// Every problem with the links of `text`, the contents of `file` (inside `root`), one line each.
fn problems(root: &Path, file: &Path, text: &str) -> Vec<String> {
    let shown = file.strip_prefix(root).unwrap_or(file).display().to_string();
    let mut found = Vec::new();
    for (number, line) in prose_lines(text).iter().enumerate() {
        for target in targets(line) {
            let at = format!("{shown}:{}: `{target}`", number + 1);
            let scheme = target.split_once(':').map(|(s, _)| s).filter(|s| s.chars().all(|c| c.is_ascii_alphabetic()));
            if let Some(scheme) = scheme {
                if !matches!(scheme, "http" | "https" | "mailto") {
                    found.push(format!("{at}: only http(s) and mailto links may leave the repository"));
                }
                continue;
            }
            let (path, anchor) = target.split_once('#').map_or((target, None), |(p, a)| (p, Some(a)));
            if path.is_empty() {
                if let Some(anchor) = anchor.filter(|a| !anchors(text).contains(*a)) {
                    found.push(format!("{at}: no heading with the anchor #{anchor} here"));
                }
                continue;
            }
            let Some(resolved) = resolve(root, file.parent().expect("a file has a folder"), path) else {
                found.push(format!("{at}: points outside the repository, which a fresh clone does not have"));
                continue;
            };
            if !resolved.exists() {
                found.push(format!("{at}: no such file in the repository"));
                continue;
            }
            let Some(anchor) = anchor else { continue };
            if resolved.extension().is_some_and(|e| e == "md") {
                let other = fs::read_to_string(&resolved).expect("readable Markdown");
                if !anchors(&other).contains(anchor) {
                    found.push(format!("{at}: no heading with the anchor #{anchor} there"));
                }
            }
        }
    }
    found
}

#[test]
fn every_relative_link_and_anchor_in_the_docs_resolves() {
    let root = repo_root();
    let mut files = Vec::new();
    markdown_files(&root, &mut files);
    assert!(files.contains(&root.join("README.md")), "README.md is read");
    assert!(files.iter().any(|f| f.starts_with(root.join("docs"))), "docs/ is read");
    let found: Vec<String> = files
        .iter()
        .flat_map(|file| problems(&root, file, &fs::read_to_string(file).expect("readable Markdown")))
        .collect();
    assert!(found.is_empty(), "broken documentation links:\n{}", found.join("\n"));
}

#[test]
fn broken_links_anchors_and_links_out_of_the_clone_are_reported() {
    let root = repo_root();
    let file = root.join("docs/example.md");
    let text = "# A heading\n\
                [ok](../README.md) [ok](#a-heading) [ok](https://example.org/x) [ok](../docs)\n\
                [missing](nope.md) [anchor](#no-such-heading) [outside](../../shared/DESIGN.md)\n\
                [scheme](file:///etc/passwd) [heading elsewhere](../README.md#no-such-heading)\n\
                ```\n[in code](nope.md)\n```\n`[inline](nope.md)`\n";
    let found = problems(&root, &file, text);
    let expect = [
        "docs/example.md:3: `nope.md`: no such file",
        "docs/example.md:3: `#no-such-heading`: no heading",
        "docs/example.md:3: `../../shared/DESIGN.md`: points outside the repository",
        "docs/example.md:4: `file:///etc/passwd`: only http(s)",
        "docs/example.md:4: `../README.md#no-such-heading`: no heading",
    ];
    assert_eq!(found.len(), expect.len(), "{found:#?}");
    for (got, want) in found.iter().zip(expect) {
        assert!(got.starts_with(want), "{got} should start with {want}");
    }
}

#[test]
fn anchors_follow_github_slugs() {
    let text = "# Quick start (Debian/Ubuntu)\n## Many avatars: Slurm batches\n### `texavatars view`\n\
                ## Notes\n## Notes\n```\n# not a heading\n```\n";
    let found = anchors(text);
    for want in ["quick-start-debianubuntu", "many-avatars-slurm-batches", "texavatars-view", "notes", "notes-1"] {
        assert!(found.contains(want), "{want} in {found:?}");
    }
    assert!(!found.contains("not-a-heading"));
}
