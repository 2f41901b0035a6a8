"""Robot-to-robot links drawn with their packet reception ratio, for the rows' pictures.

:func:`frame_links` takes the radio's record of one tick
(:class:`commflock.bus.messages.R2RFrames`: each frame's sender, receiver, PRR and arrival
tick or -1) and the bodies' positions, and returns the links' ends, PRRs and whether each
frame was lost; :func:`draw_links` draws any such set of links on a map, coloured and
widened by PRR on one fixed scale (0 to 1, so pictures compare), lost frames marked with
a red cross a third of the way from the sender, and returns the mappable for the colour
bar (:func:`prr_colorbar`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Collection

import numpy as np
from numpy.typing import ArrayLike

from commflock.bus.messages import R2RFrames

__all__ = ["Links", "PRR_CMAP", "draw_links", "frame_links", "prr_colorbar"]

#: the colour map of every PRR drawn (0: red end, 1: green end)
PRR_CMAP = "RdYlGn"


@dataclass(frozen=True)
class Links:
    """Links between robots at one tick: ends ``a`` and ``b`` (M, 2) [m], ``prr`` (M,), ``lost`` (M,) bool."""

    a: np.ndarray
    b: np.ndarray
    prr: np.ndarray
    lost: np.ndarray

    def __len__(self) -> int:
        return len(self.prr)


def frame_links(frames: R2RFrames, positions: ArrayLike, *, families: Collection[str] | None = None,
                members: Collection[int] | None = None) -> Links:
    """The frames of one tick's record as links between the senders' and receivers' positions.

    Parameters
    ----------
    frames : R2RFrames
        The radio's record of the tick.
    positions : (N, 2) array_like
        Every robot's position [m] at that tick, row ``i`` robot ``i``.
    families : collection of str, optional
        Keep only these frame families (``"yield"``, ``"heading"``, ``"relay"``, ``"snr"``).
    members : collection of int, optional
        Keep only frames whose sender and receiver are both in it.

    Returns
    -------
    Links
        One link per (frame, receiver), ``lost`` where the frame's arrival is -1.
    """
    pos = np.asarray(positions, dtype=float).reshape(-1, 2)
    keep = [i for i, (fam, s, r) in enumerate(zip(frames.family, frames.sender, frames.receiver))
            if (families is None or fam in families) and (members is None or (s in members and r in members))]
    s = np.array([frames.sender[i] for i in keep], dtype=int)
    r = np.array([frames.receiver[i] for i in keep], dtype=int)
    return Links(pos[s].reshape(-1, 2), pos[r].reshape(-1, 2), np.array([frames.prr[i] for i in keep], dtype=float),
                 np.array([frames.arrival[i] < 0 for i in keep], dtype=bool))


def draw_links(ax: Any, links: Links, *, arrows: bool = False, width: float = 1.0, label: str | None = "lost frame") -> Any:
    """Draw ``links`` on ``ax``: colour and width by PRR (the weaker the wider, on top), lost frames crossed in red.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
        Where to draw.
    links : Links
        The links.
    arrows : bool, default False
        Draw each link as an arrow from sender to receiver (a relay's direction).
    width : float, default 1
        Line width [pt] of a link of PRR 1; a link of PRR 0 is four times as wide, so that the
        few weak links of a swarm stand out of the many strong ones.
    label : str or None, default "lost frame"
        Legend label of the lost-frame marker (drawn only if a frame was lost).

    Returns
    -------
    matplotlib.cm.ScalarMappable
        The PRR colour scale, for :func:`prr_colorbar`.
    """
    import matplotlib.pyplot as plt
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    norm, cmap = Normalize(0.0, 1.0), plt.get_cmap(PRR_CMAP)
    # the weak links last, so the few that matter are not hidden under the many strong ones
    for i in np.argsort(-links.prr, kind="stable"):
        a, b, p = links.a[i], links.b[i], float(links.prr[i])
        lw = width * (4.0 - 3.0 * p)
        if arrows:
            ax.annotate("", xy=b, xytext=a, arrowprops={"arrowstyle": "->", "color": cmap(norm(p)), "lw": lw})
        else:
            ax.plot([a[0], b[0]], [a[1], b[1]], color=cmap(norm(p)), lw=lw, solid_capstyle="round", zorder=2)
    if links.lost.any():
        at = links.a[links.lost] + (links.b[links.lost] - links.a[links.lost]) / 3.0
        ax.plot(at[:, 0], at[:, 1], "x", color="red", ms=8, mew=2, zorder=6, label=label)
    return ScalarMappable(norm=norm, cmap=cmap)


def prr_colorbar(fig: Any, mappable: Any, ax: Any, *, what: str = "link PRR", orientation: str = "vertical") -> Any:
    """The colour bar of a :func:`draw_links` scale beside ``ax`` (``orientation="horizontal"``: below it)."""
    return fig.colorbar(mappable, ax=ax, label=what, fraction=0.046, pad=0.02 if orientation == "vertical" else 0.12,
                        orientation=orientation)
