//! The payload tables of docs/protocol.md, parsed: what tests/protocol_doc.rs compares with the
//! samples' schemas.

/// One documented payload: its type name, size and fields as (offset, name, type).
#[derive(Debug, Clone, PartialEq)]
pub struct DocumentedPayload {
    pub type_name: String,
    pub size: usize,
    pub fields: Vec<(usize, String, String)>,
}

/// Every `### \`TYPE\` (N bytes)` section under `## Payloads` of docs/protocol.md with its
/// offset table.
pub fn documented_payloads() -> Vec<DocumentedPayload> {
    let text = std::fs::read_to_string(super::repo_file("docs/protocol.md")).unwrap();
    let section = text
        .split("\n## ")
        .find(|s| s.starts_with("Payloads"))
        .expect("a ## Payloads section");
    let mut payloads: Vec<DocumentedPayload> = Vec::new();
    for line in section.lines() {
        if let Some(heading) = line.strip_prefix("### `") {
            let (type_name, rest) = heading.split_once("` (").expect("### `TYPE` (N bytes)");
            let size = rest
                .strip_suffix(" bytes)")
                .and_then(|n| n.parse().ok())
                .unwrap_or_else(|| panic!("size in {line:?}"));
            payloads.push(DocumentedPayload {
                type_name: type_name.to_string(),
                size,
                fields: Vec::new(),
            });
        } else if let (Some(payload), Some(row)) = (payloads.last_mut(), line.strip_prefix("| ")) {
            let cells: Vec<&str> = row.split(" | ").map(str::trim).collect();
            if let (Ok(offset), [_, name, ty, ..]) = (cells[0].parse::<usize>(), cells.as_slice()) {
                payload
                    .fields
                    .push((offset, name.to_string(), ty.to_string()));
            }
        }
    }
    payloads
}
