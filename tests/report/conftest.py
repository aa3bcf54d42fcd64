"""Shared checks of the figure tests: what a figure has drawn."""

from types import SimpleNamespace

import pytest
from matplotlib.figure import Figure


def n_lines_and_collections(fig: Figure) -> tuple[int, int]:
    return (sum(len(ax.get_lines()) for ax in fig.axes),
            sum(len(ax.collections) for ax in fig.axes))


def has_data(fig_or_ax) -> bool:
    axes = fig_or_ax.axes if isinstance(fig_or_ax, Figure) else [fig_or_ax]
    return any(len(line.get_xdata()) > 0 for ax in axes for line in ax.get_lines())


def labelled(fig: Figure) -> None:
    """Every axes with data has x and y labels, its own or a shared sibling's."""
    for ax in fig.axes:
        if ax.get_lines() or ax.collections:
            xs = ax.get_shared_x_axes().get_siblings(ax)
            ys = ax.get_shared_y_axes().get_siblings(ax)
            assert any(a.get_xlabel() for a in xs), ax.get_title()
            assert any(a.get_ylabel() for a in ys), ax.get_title()


def legend_texts(fig: Figure) -> list[str]:
    return [t.get_text() for ax in fig.axes if ax.get_legend() for t in ax.get_legend().texts]


@pytest.fixture
def checks():
    """has_data, labelled, legend_texts, n_lines_and_collections."""
    return SimpleNamespace(has_data=has_data, labelled=labelled, legend_texts=legend_texts,
                           n_lines_and_collections=n_lines_and_collections)
