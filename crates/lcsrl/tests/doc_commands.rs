//! Every `lcsrl` command written in README.md, CONTRIBUTING.md, docs/ and experiments/ parses
//! as written: its subcommand, flags and values are the command line's (clap's own parser, as
//! `lcsrl` runs it; files named need not exist here). And every `bash scripts/…` or `bash
//! experiments/…` script they name exists, as does every configuration or task file passed
//! by `--config` / `--task` that lives in the repository (`configs/`, `experiments/`).

use std::path::{Path, PathBuf};

use clap::Parser;
use lcsrl::cli::Cli;

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The markdown files whose commands are checked.
fn documents() -> Vec<PathBuf> {
    let root = repo();
    let mut out = vec![root.join("README.md"), root.join("CONTRIBUTING.md")];
    for dir in ["docs", "experiments"] {
        let mut stack = vec![root.join(dir)];
        while let Some(d) = stack.pop() {
            for e in std::fs::read_dir(&d).expect("read dir") {
                let p = e.expect("entry").path();
                if p.is_dir() {
                    stack.push(p);
                } else if p.extension().is_some_and(|x| x == "md") {
                    out.push(p);
                }
            }
        }
    }
    out.sort();
    out
}

/// Shell words of one command line: quotes removed, a trailing comment dropped; `None` for a
/// line the test does not read (substitutions, variables in the words).
fn words(line: &str) -> Option<Vec<String>> {
    let (mut out, mut cur, mut quote, mut any) = (Vec::new(), String::new(), None, false);
    for c in line.chars() {
        match (quote, c) {
            (None, '\'' | '"') => {
                quote = Some(c);
                any = true;
            }
            (Some(q), c) if c == q => quote = None,
            (None, '#') if cur.is_empty() => break,
            (None, ' ' | '\t') => {
                if any {
                    out.push(std::mem::take(&mut cur));
                    any = false;
                }
            }
            (_, c) => {
                cur.push(c);
                any = true;
            }
        }
    }
    if any {
        out.push(cur);
    }
    if out
        .iter()
        .any(|w| w.contains('$') || w.contains('`') || w.contains('<'))
    {
        return None;
    }
    Some(out)
}

/// The commands of a markdown text (line, words joined by U+001F, whether in a code block):
/// inside code blocks and inline code, every `lcsrl …`
/// (after environment assignments, `target/release/lcsrl` or `runs/binN/lcsrl` too), cut at
/// the first `|`, `>`, `&&`, `;` or `&`; lines continued with `\` joined.
fn commands(text: &str) -> Vec<(usize, String, bool)> {
    let mut spans: Vec<(usize, String, bool)> = Vec::new();
    let mut in_block = false;
    let mut pending: Option<(usize, String)> = None;
    for (i, line) in text.lines().enumerate() {
        if line.trim_start().starts_with("```") {
            in_block = !in_block;
            continue;
        }
        if in_block {
            let l = line.trim_end();
            match pending.take() {
                Some((n, mut acc)) => {
                    acc.push(' ');
                    acc.push_str(l.trim_end_matches('\\'));
                    if l.ends_with('\\') {
                        pending = Some((n, acc));
                    } else {
                        spans.push((n, acc, true));
                    }
                }
                None if l.ends_with('\\') => {
                    pending = Some((i + 1, l.trim_end_matches('\\').to_string()))
                }
                None => spans.push((i + 1, l.to_string(), true)),
            }
        } else {
            // Inline code spans.
            for (k, part) in line.split('`').enumerate() {
                if k % 2 == 1 {
                    spans.push((i + 1, part.to_string(), false));
                }
            }
        }
    }
    let mut out = Vec::new();
    for (n, s, block) in spans {
        let cut = ["|", ">", "&&", ";", " &"]
            .iter()
            .filter_map(|t| s.find(t))
            .min()
            .unwrap_or(s.len());
        let s = s[..cut].trim();
        let Some(w) = words(s) else { continue };
        // Skip leading VAR=value assignments and `nice`/`time` wrappers.
        let mut k = 0;
        while k < w.len()
            && (w[k].contains('=') && !w[k].starts_with('-')
                || ["nice", "time"].contains(&w[k].as_str()))
        {
            k += 1;
        }
        if k < w.len() && (w[k] == "lcsrl" || w[k].ends_with("/lcsrl")) && w.len() > k + 1 {
            out.push((n, w[k..].join("\u{1f}"), block));
        }
    }
    out
}

#[test]
fn every_documented_command_parses() {
    let mut checked = 0;
    let mut bad = Vec::new();
    for doc in documents() {
        let text = std::fs::read_to_string(&doc).expect("read doc");
        for (line, cmd, block) in commands(&text) {
            let mut argv: Vec<String> = cmd.split('\u{1f}').map(String::from).collect();
            argv[0] = "lcsrl".into();
            // `lcsrl eval RUN/model.json`-style placeholders parse like any path.
            checked += 1;
            if let Err(e) = Cli::try_parse_from(&argv) {
                use clap::error::ErrorKind as K;
                let placeholder = argv.iter().any(|w| {
                    !w.is_empty() && w.chars().all(|c| c.is_ascii_uppercase() || c == '_')
                });
                let ok = match e.kind() {
                    K::DisplayHelp
                    | K::DisplayVersion
                    | K::DisplayHelpOnMissingArgumentOrSubcommand => true,
                    // Prose names a command or a flag without all its arguments.
                    K::MissingRequiredArgument | K::InvalidValue | K::MissingSubcommand => !block,
                    // A template's placeholder (`--seed S`, `--config FILE`).
                    K::ValueValidation => placeholder,
                    _ => false,
                };
                if ok {
                    continue;
                }
                let first = e.to_string().lines().next().unwrap_or("").to_string();
                bad.push(format!(
                    "{}:{line}: `{}`: {first}",
                    doc.strip_prefix(repo()).unwrap_or(&doc).display(),
                    argv.join(" ")
                ));
            }
            // The repository's own files the command names exist.
            for pair in argv.windows(2) {
                if ["--config", "--task", "--tasks", "--config-dir"].contains(&pair[0].as_str()) {
                    for f in pair[1].split(',') {
                        let in_repo = f.starts_with("configs/") || f.starts_with("experiments/");
                        if in_repo && !repo().join(f).exists() {
                            bad.push(format!(
                                "{}:{line}: {f} does not exist",
                                doc.strip_prefix(repo()).unwrap_or(&doc).display()
                            ));
                        }
                    }
                }
            }
        }
    }
    assert!(checked > 30, "only {checked} commands found");
    assert!(
        bad.is_empty(),
        "{} of {checked} documented commands fail:\n{}",
        bad.len(),
        bad.join("\n")
    );
}

#[test]
fn every_documented_script_exists() {
    let mut bad = Vec::new();
    for doc in documents() {
        let text = std::fs::read_to_string(&doc).expect("read doc");
        for (i, line) in text.lines().enumerate() {
            for part in line.split(|c: char| c == '`' || c.is_whitespace()) {
                let p = part.trim_matches(|c: char| c == '(' || c == ')' || c == ',' || c == '.');
                let script = (p.starts_with("scripts/") || p.starts_with("experiments/"))
                    && (p.ends_with(".sh") || p.ends_with(".py"));
                if script && !repo().join(p).is_file() {
                    bad.push(format!(
                        "{}:{}: {p} does not exist",
                        doc.strip_prefix(repo()).unwrap_or(&doc).display(),
                        i + 1
                    ));
                }
            }
        }
    }
    assert!(bad.is_empty(), "{}", bad.join("\n"));
}

#[test]
fn the_reader_finds_commands_as_written() {
    let md = "Run `lcsrl eval runs/x/model.json --goals 10` or\n```\nRAYON_NUM_THREADS=1 target/release/lcsrl train --task cube \\\n  --seed 1 --out runs/y > log  # why\necho lcsrl\n```\n";
    let c = commands(md);
    assert_eq!(c.len(), 2, "{c:?}");
    assert!(!c[0].2 && c[1].2);
    assert_eq!(
        c[0].1.replace('\u{1f}', " "),
        "lcsrl eval runs/x/model.json --goals 10"
    );
    assert_eq!(c[1].0, 3);
    assert_eq!(
        c[1].1.replace('\u{1f}', " "),
        "target/release/lcsrl train --task cube --seed 1 --out runs/y"
    );
}
