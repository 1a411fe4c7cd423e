"""The console table of a campaign: one line per bag, in ``campaign.csv``'s order."""

from __future__ import annotations

from rich.console import Console
from rich.table import Table

from seca_ros.campaign.files import ordered


def _cell(v, fmt: str) -> str:
    return "—" if v is None else format(v, fmt)


def campaign_table(results: list, title: str | None = None) -> Table:
    """One line per bag of a campaign, in campaign.csv's order."""
    table = Table(title=title or f"campaign of {len(results)} bags")
    for name, justify in (("bag", "left"), ("status", "left"), ("samples", "right"),
                          ("duration [s]", "right"), ("engagements", "right"),
                          ("μ̂", "right"), ("kiss [mm]", "right"),
                          ("Tc engaged rms RISE / PI / fused [N m]", "right")):
        table.add_column(name, justify=justify, overflow="fold")
    for r in ordered(results):
        row = r.row
        rms = " / ".join(_cell(row.get(f"{e}_clutch_engaged_rms"), ".2f")
                         for e in ("rise", "pi", "fused"))
        kiss = row.get("kiss_hat")
        table.add_row(r.bag, row.get("status") or r.status, _cell(row.get("samples"), ","),
                      _cell(row.get("duration_s"), ".1f"), _cell(row.get("engagements"), "d"),
                      _cell(row.get("mu_hat"), ".4f"),
                      _cell(None if kiss is None else kiss * 1e3, ".4f"), rms)
    return table


def print_campaign(results: list, lines: list[str] | None = None,
                   console: Console | None = None) -> None:
    console = console or Console(width=max(120, Console().width))
    console.print(campaign_table(results))
    for line in lines or []:
        console.print(line, markup=False, highlight=False, soft_wrap=True)
