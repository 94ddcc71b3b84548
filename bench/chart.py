"""Speed-against-accuracy plotting shared by the benchmarks."""


def labelled_line(ax, entries, x, y, text, offset=(4, 4), **style):
    """Plot ``entries`` (dicts) as one line of ``entry[x]`` against ``entry[y]``, each point
    annotated with ``text(entry)``; ``style`` goes to ``ax.plot`` (its colour to the labels)."""
    ax.plot([e[x] for e in entries], [e[y] for e in entries], **style)
    for e in entries:
        ax.annotate(text(e), (e[x], e[y]), textcoords='offset points', xytext=offset,
                    fontsize=7, color=style.get('color'))


def cycles_line(ax, entries, x='seconds', y='relative_rmse'):
    """Cycles' own bakes at several sample counts, in grey, labelled with the samples."""
    labelled_line(ax, entries, x, y, lambda e: f"{e['samples']} spp", marker='^', color='grey',
                  label='Cycles bake (samples)')
