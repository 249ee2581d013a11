"""The model page's equations are MathJax, one relation per line.

docs/model.md once set its constitutive block as two relations per line (724
px wide in a 624 px column at 1280 px, so Pi(g) and h(phi) hid behind a
scroll bar) and its formulas as code spans.
"""

from __future__ import annotations

import re

from helpers import ROOT

MODEL = (ROOT / "docs" / "model.md").read_text()

#: glyphs of one display line, as :func:`_glyphs` counts them. The old
#: two-relation line (T_yy and h) counts 54 and was measured 724 px wide in
#: the issue (13.4 px a glyph), so 40 glyphs are about 540 px of the 624 px
#: column at 1280 px; the widest line now, T_yy's, counts 32 (about 430 px)
MAX_GLYPHS = 40


def _glyphs(line: str) -> int:
    """Roughly the rendered width of a TeX line in glyphs: a command is one
    glyph, a fraction as wide as its wider part, spacing and alignment none."""
    tex = re.sub(
        r"\\[,;!]|\\q?quad|&|\\(begin|end)\{\w+\}|\\(left|right)|\s+", "", line
    )
    frac = re.compile(r"\\[dt]?frac\{([^{}]*)\}\{([^{}]*)\}")
    while frac.search(tex):
        tex = frac.sub(lambda m: max(m.group(1), m.group(2), key=len), tex)
    tex = re.sub(r"\\[a-zA-Z]+", "x", tex)
    return len(re.sub(r"[{}^_]", "", tex))


def _display_blocks(text: str) -> list[str]:
    return re.findall(r"^\$\$\n(.*?)\n\$\$", text, flags=re.DOTALL | re.MULTILINE)


def test_dollar_math_is_enabled():
    conf = (ROOT / "docs" / "conf.py").read_text()
    assert re.search(r"myst_enable_extensions = \[[^]]*\"dollarmath\"", conf)
    assert '"amsmath"' in conf and '"sphinx.ext.mathjax"' in conf


def test_display_lines_fit_the_column():
    blocks = _display_blocks(MODEL)
    assert len(blocks) >= 5
    for block in blocks:
        for line in re.split(r"\\\\", block):
            assert _glyphs(line) <= MAX_GLYPHS, (_glyphs(line), line)


def test_constitutive_relations_are_math_not_code():
    block = next(b for b in _display_blocks(MODEL) if "T_{yy} &=" in b)
    for relation in (r"\tau &=", r"\Pi(g) &=", r"T_{yy} &=", r"h(\phi) &="):
        assert relation in block, relation
    table = MODEL.split("## Constitutive functions")[1].split("## Balances")[0]
    rows = [r for r in table.splitlines() if r.startswith("| ") and "---" not in r]
    for row in rows[1:]:
        formula = row.split(" | ")[1]
        assert "$" in formula and "`" not in formula, row
    # the 2x2 system and its determinant too
    assert any(r"\begin{pmatrix}" in b for b in _display_blocks(MODEL))
    assert any("D = {}" in b for b in _display_blocks(MODEL))


#: what makes a code span on the model page a formula, not code: a relation
#: or an operator between spaces (``2 M1 + M2 >= 0``, ``= N``), a power (``phi^2``), a
#: derivative's prime (``U'``, ``h'(phi)``; a Python string's quote follows
#: ``[`` or precedes ``]``), or a quotient of symbols (``dh/dy``, ``1/S``; a
#: file path has a suffix). Code keeps its spans: names (``phi_c``,
#: ``granpde.core.model``), calls with keywords spelt as Python spells them
#: (``tol=1e-10``, ``Params(Br=10)``), file names.
FORMULA = re.compile(
    r" (?:=|==|<=|>=|<|>|\+|-|\*|/) "
    r"|^[=<>] "
    r"|\^"
    r"|[A-Za-z)]'+(?![A-Za-z_\]])"
    r"|^[^.]*\b\w+/\w+\b[^.]*$"
)


def code_spans(text: str) -> list[str]:
    """The inline code spans of a Markdown page (CommonMark: a run of
    backticks up to the next run of the same length; fenced blocks and
    display math left out), their line breaks as spaces."""
    text = re.sub(r"^```.*?^```", "", text, flags=re.DOTALL | re.MULTILINE)
    text = re.sub(r"^\$\$\n.*?\n\$\$", "", text, flags=re.DOTALL | re.MULTILINE)
    spans = re.findall(r"(?<!`)(`+)(?!`)(.+?)(?<!`)\1(?!`)", text, flags=re.DOTALL)
    return [" ".join(body.split()) for _, body in spans]


def test_code_spans_on_the_model_page_are_code_not_formulas():
    """docs/model.md had 157 code spans, 56 of them formulas by this rule
    (``Bp < 0``, ``dh/dy``, ``z = [U, U', phi, Q]``, ...); those and 11 single
    symbols (``U(y)``, ``m``, ``w``, ...) are MathJax now, and the 90 spans
    left are code."""
    spans = code_spans(MODEL)
    formulas = [s for s in spans if FORMULA.search(s)]
    assert formulas == [], formulas
    assert len(spans) >= 80  # the page's code names are still spans


def test_the_formula_rule_sees_the_old_spans_and_spares_code():
    for formula in (
        "2 M1 + M2 >= 0",
        "Br h(phi) phi^2",
        "dh/dy",
        "1/S",
        "h'(phi)",
        "z = [U, U', phi, Q]",
        "= N",
        "(U'', phi')",
        "dx/dv = A^-1 (dr/dv - (dA/dv) x)",
    ):
        assert FORMULA.search(formula), formula
    for code in (
        "phi_c",
        "granpde.core.model",
        "tol=1e-10",
        "Params(Br=10)",
        'attrs["error_estimate"]',
        "attrs['status']",
        "benchmarks/steady.py",
        "solve_steady(params, settings=None, *, y=None, initial=None, **overrides)",
        "*_derivs",
    ):
        assert not FORMULA.search(code), code
