"""The README's figures follow the committed evaluation report (tools/readme_tables.py)."""
import importlib.util
import json
import os

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def load_tool():
    spec = importlib.util.spec_from_file_location("readme_tables", os.path.join(ROOT, "tools", "readme_tables.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_readmes_per_action_table_is_the_reports():
    tool = load_tool()
    assert tool.main(["--check"]) == 0, "run python tools/readme_tables.py after posegen eval"
    with open(tool.REPORT, encoding="utf-8") as f:
        report = json.load(f)
    generated = report["rows"]["default"]["per_action"]["actions"]["walk"]["leg_swing"]
    data = report["rows"]["ground truth (test clips)"]["per_action"]["actions"]["walk"]["leg_swing"]
    table = tool.action_table(report)
    assert f"| walk | {data:.3g} / {generated:.3g} |" in table
    # A stale figure is caught: the table written into a README with other numbers changes it.
    with open(tool.README, encoding="utf-8") as f:
        readme = f.read()
    stale = readme.replace(table.splitlines()[2], "| walk | 0.155 / 0.999 |")
    assert stale != readme and tool.readme_with_table(stale, table) == readme
