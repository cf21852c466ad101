"""A failing rig test's figure: each signal it waited on over the simulated time it ran, choices by their DBC
names — what an HTML report shows beside the test's traceback."""

from __future__ import annotations

import io
from typing import Any


def waited_signals_png(rig: Any) -> bytes | None:
    """PNG of every ``Message.Signal`` the rig's ``wait_for`` was asked for (one panel each, step plot of the
    frames seen); None if it waited on none or saw none of them."""
    series = []
    for signal in rig.waited:
        message, name = signal.split(".", 1)
        frames = rig.frames(message)
        if frames:
            series.append((signal, [f.t * 1e3 for f in frames], [f.signals[name] for f in frames]))
    if not series:
        return None
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8, 1.8 * len(series) + 0.6))
    axes = fig.subplots(len(series), 1, sharex=True, squeeze=False)[:, 0]
    for ax, (signal, t_ms, values) in zip(axes, series, strict=True):
        if any(isinstance(v, str) for v in values):  # a choice: its names on the axis, in order of appearance
            names = list(dict.fromkeys(str(v) for v in values))
            ax.step(t_ms, [names.index(str(v)) for v in values], where="post")
            ax.set_yticks(range(len(names)), names)
        else:
            ax.step(t_ms, values, where="post")
        ax.set_ylabel(signal.split(".", 1)[1])
        ax.set_title(signal, fontsize=9, loc="left")
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("simulated time, ms")
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=80)
    return buffer.getvalue()
