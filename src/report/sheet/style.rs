//! The sheet's stylesheet: inline, so the page needs nothing from the network, and A4 when
//! printed.

/// The whole stylesheet.
pub(super) const CSS: &str = r#"
@page { size: A4; margin: 12mm }
* { box-sizing: border-box; -webkit-print-color-adjust: exact; print-color-adjust: exact }
html { color-scheme: light }
body { font-family: system-ui, -apple-system, "Segoe UI", Roboto, "Helvetica Neue", Arial, sans-serif;
  font-size: 11pt; line-height: 1.4; color: #222; background: #fff; max-width: 190mm; margin: 0 auto; padding: 1em }
header h1 { font-size: 1.7em; margin: 0 }
.subtitle { margin: 0 0 1em; color: #555; font-size: 1.1em; overflow-wrap: anywhere }
h2 { font-size: 1.25em; margin: 1.6em 0 .5em; padding-bottom: .2em; border-bottom: 1px solid #ddd; break-after: avoid }
section > p { margin: .3em 0 .8em }
.facts { display: grid; grid-template-columns: max-content 1fr; gap: .25em 1.2em; margin: 0 }
.facts dt { color: #555 }
.facts dd { margin: 0; font-weight: 600; overflow-wrap: anywhere }
.warning { border: 2px solid #c0392b; background: #fdecea; color: #7b1f16; padding: .6em .8em; border-radius: 4px; margin: 1em 0; break-inside: avoid }
figure { margin: 0 0 1em; break-inside: avoid }
figcaption { font-size: .9em; color: #555; margin-top: .3em }
img { display: block; max-width: 100%; height: auto; border: 1px solid #e3e3e3; background: #fafafa }
.missing { display: flex; align-items: center; justify-content: center; aspect-ratio: 1; border: 1px dashed #bbb; color: #888 }
table { width: 100%; border-collapse: collapse; font-size: .88em }
th, td { text-align: left; vertical-align: top; padding: .35em .45em; border-bottom: 1px solid #e3e3e3 }
thead th { background: #f3f4f6; border-bottom: 1px solid #ccc }
tr { break-inside: avoid }
.num { text-align: right; font-variant-numeric: tabular-nums }
td.num { white-space: nowrap }
.note { font-size: .85em; color: #555 }
.swatch { display: inline-block; width: .9em; height: .9em; margin-right: .35em; vertical-align: -.1em; border-radius: 2px; border: 1px solid rgba(0,0,0,.35) }
.cards { display: grid; grid-template-columns: repeat(2, minmax(0, 1fr)); gap: 1em }
.card figcaption { color: #222 }
.card .file { color: #555 }
ol.steps { padding-left: 1.6em }
ol.steps li { margin: .35em 0; break-inside: avoid }
.chart svg { display: block; width: 100%; height: auto; break-inside: avoid }
footer { margin-top: 2em; padding-top: .5em; border-top: 1px solid #ddd; font-size: .8em; color: #666 }
footer dl { display: flex; flex-wrap: wrap; gap: .2em 1.4em; margin: .3em 0 0 }
footer dt { display: inline }
footer dd { display: inline; margin: 0 0 0 .3em; color: #333 }
@media print { body { max-width: none; padding: 0 } }
"#;
