//! Helpers shared by the integration tests: the size table of `docs/wire.md`.
#![allow(dead_code)]

use shared::Kind;

/// One row of the size table in `docs/wire.md`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SizeRow {
    pub kind: Kind,
    pub tag: usize,
    pub payload_min: usize,
    pub payload_max: usize,
    pub frame_min: usize,
    pub frame_max: usize,
}

pub const WIRE_MD: &str = include_str!("../../../docs/wire.md");

fn kind_named(name: &str) -> Option<Kind> {
    Some(match name {
        "Transition" => Kind::Transition,
        "PolicyHeader" => Kind::PolicyHeader,
        "PolicyChunk" => Kind::PolicyChunk,
        "MapTile" => Kind::MapTile,
        "UpdateRequest" => Kind::UpdateRequest,
        "PoseForecast" => Kind::PoseForecast,
        "Heartbeat" => Kind::Heartbeat,
        _ => return None,
    })
}

/// Parses the rows between `<!-- wire-sizes:begin -->` and
/// `<!-- wire-sizes:end -->`; panics (test failure) with the line on any
/// malformed row, so the table cannot silently drift out of the test.
pub fn doc_sizes() -> Vec<SizeRow> {
    let begin = WIRE_MD
        .find("<!-- wire-sizes:begin -->")
        .expect("begin marker in docs/wire.md");
    let end = WIRE_MD
        .find("<!-- wire-sizes:end -->")
        .expect("end marker in docs/wire.md");
    let mut rows = Vec::new();
    for line in WIRE_MD[begin..end].lines() {
        let line = line.trim();
        if !line.starts_with("| `") {
            continue;
        }
        let cells: Vec<&str> = line
            .trim_matches('|')
            .split('|')
            .map(|c| c.trim().trim_matches('`'))
            .collect();
        assert_eq!(
            cells.len(),
            7,
            "docs/wire.md size row has 7 columns: {line}"
        );
        let num = |i: usize| -> usize {
            cells[i]
                .parse()
                .unwrap_or_else(|_| panic!("docs/wire.md: column {i} is not a number: {line}"))
        };
        let kind =
            kind_named(cells[0]).unwrap_or_else(|| panic!("docs/wire.md: unknown message {line}"));
        assert_eq!(num(1), kind as usize, "docs/wire.md: kind byte of {line}");
        rows.push(SizeRow {
            kind,
            tag: num(2),
            payload_min: num(3),
            payload_max: num(4),
            frame_min: num(5),
            frame_max: num(6),
        });
    }
    rows
}

pub fn row(kind: Kind) -> SizeRow {
    doc_sizes()
        .into_iter()
        .find(|r| r.kind == kind)
        .unwrap_or_else(|| panic!("docs/wire.md has no size row for {kind:?}"))
}
