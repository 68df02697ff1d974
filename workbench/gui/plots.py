"""pyqtgraph building blocks for the analysis tabs (Fit, Diagnose, Simulator).

    panel = ComparisonPanel("displacement [mm]")      # force vs x: measured and model, residual below
    panel.set_data(x, measured, model)
    bars = HistoryChart(); bars.set_history(["base", "+fluid_inertia"], [5.1, 1.2], [5.3, 1.3])
    export_widget(panel, "out.svg")                    # PNG or SVG by suffix

Every curve is created once and updated with `setData` (cheap redraws); long records are
thinned to `MAX_POINTS` before plotting (the view is a picture, the numbers come from fits/).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pyqtgraph as pg
from pyqtgraph.exporters import Exporter, SVGExporter
from PySide6.QtCore import Qt
from PySide6.QtWidgets import QVBoxLayout, QWidget

MAX_POINTS = 8000
MEASURED_PEN = pg.mkPen((40, 40, 40), width=1.2)
MODEL_PEN = pg.mkPen((214, 39, 40), width=1.4)
RESIDUAL_PEN = pg.mkPen((31, 119, 180), width=1.0)
UNSCORED_PEN = pg.mkPen((185, 185, 185), width=1.0)     # transients and settle: kept, not scored
PASSIVE_PEN = pg.mkPen((90, 90, 90), width=1.3)
MR_PEN = pg.mkPen((214, 39, 40), width=1.5)

pg.setConfigOptions(antialias=True, background="w", foreground="k")


def thin(*arrays, max_points: int = MAX_POINTS):
    """Every k-th sample so that at most `max_points` remain (same k for all arrays)."""
    n = len(arrays[0])
    step = max(1, int(np.ceil(n / max_points)))
    return tuple(np.asarray(a)[::step] for a in arrays)


def pieces(x, *ys, breaks=None):
    """Finite, thinned arrays with a NaN wherever a new continuous piece starts (`breaks`
    True), so that a line drawn with connect="finite" never joins two pieces."""
    x = np.asarray(x, float)
    ys = [np.asarray(y, float) for y in ys]
    ok = np.isfinite(x)
    for y in ys:
        ok &= np.isfinite(y)
    brk = np.zeros(len(x), bool) if breaks is None else np.asarray(breaks, bool)
    # a break survives thinning: mark every kept sample whose piece differs from the last
    piece = np.cumsum(brk)[ok]
    x, *ys, piece = thin(x[ok], *(y[ok] for y in ys), piece)
    if len(piece) > 1:
        cut = np.flatnonzero(np.diff(piece) != 0) + 1
        x, *ys = (np.insert(a, cut, np.nan) for a in (x, *ys))
    return (x, *ys)


class PointCloud(pg.PlotCurveItem):
    """Many same-looking dots, each drawn as a very short, wide line segment (square caps).

    pyqtgraph's ScatterPlotItem builds per-spot records in Python: 6,000 dots cost about 15 ms
    per `setData`, and the Diagnose tab fills four such clouds at once (a 70 ms freeze). A
    curve of point pairs costs 0.2 ms."""

    def __init__(self, color=(160, 160, 160), size_px: float = 3.0):
        # opaque and without antialiasing: pyqtgraph then draws the pairs with one drawLines
        # call; a translucent pen goes through QPainterPath stroking (80 ms for 6,000 dots)
        pen = pg.mkPen(color, width=size_px)
        pen.setCapStyle(Qt.SquareCap)
        super().__init__(pen=pen, connect="pairs", antialias=False)

    def point_count(self) -> int:
        return 0 if self.xData is None else len(self.xData) // 2

    def setData(self, x=(), y=(), **style):       # noqa: N802 - pyqtgraph's name
        x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
        xx = np.repeat(x, 2)
        if len(x):      # a tiny length: Qt draws nothing for an exactly zero-length segment
            xx[1::2] += 1e-6 * max(float(np.ptp(x)), 1e-12)
        super().setData(xx, np.repeat(y, 2), **dict(style, connect="pairs"))


def styled_plot(plot: pg.PlotItem, *, left: str = "", bottom: str = "", title: str = ""):
    plot.showGrid(x=True, y=True, alpha=0.25)
    if left:
        plot.setLabel("left", left)
    if bottom:
        plot.setLabel("bottom", bottom)
    if title:
        plot.setTitle(title, size="10pt")
    return plot


#: the colours of ComparisonPanel's curves, as rich text for a label above the panels
COMPARISON_KEY = ("<span style='color:#282828'>━━ measured</span> &nbsp; "
                  "<span style='color:#d62728'>━━ model</span> &nbsp; "
                  "<span style='color:#b9b9b9'>━━ not scored (transients, settle)</span> &nbsp; "
                  "<span style='color:#1f77b4'>━━ residual (measured − model)</span>")


class ComparisonPanel(QWidget):
    """Force against one variable, measured vs model, with the residual (measured − model) below."""

    def __init__(self, xlabel: str, parent=None):
        super().__init__(parent)
        self.view = pg.GraphicsLayoutWidget()
        layout = QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        layout.addWidget(self.view)
        self.top = styled_plot(self.view.addPlot(row=0, col=0), left="force [N]")
        self.bottom = styled_plot(self.view.addPlot(row=1, col=0), left="resid. [N]",
                                  bottom=xlabel)
        self.view.ci.layout.setRowStretchFactor(0, 3)
        self.view.ci.layout.setRowStretchFactor(1, 1)
        self.bottom.setXLink(self.top)
        # no legend inside: it covered the loops' corners (the tab shows COMPARISON_KEY once)
        self.unscored = self.top.plot([], [], pen=UNSCORED_PEN)
        self.measured = self.top.plot([], [], pen=MEASURED_PEN)
        self.model = self.top.plot([], [], pen=MODEL_PEN)
        self.residual = self.bottom.plot([], [], pen=RESIDUAL_PEN)
        self.bottom.addLine(y=0, pen=pg.mkPen((150, 150, 150), style=Qt.DashLine))

    def set_title(self, text: str) -> None:
        self.top.setTitle(text, size="10pt")

    def set_data(self, x, measured, model, breaks=None, unscored=None) -> None:
        """`breaks`: True where a new continuous piece starts (no line is drawn into it).
        `unscored`: (x, measured, breaks) of the rows left out of scoring (flagged transients,
        settle intervals), drawn grey behind the rest."""
        x, measured, model = pieces(x, measured, model, breaks=breaks)
        self.measured.setData(x, measured, connect="finite")
        self.model.setData(x, model, connect="finite")
        self.residual.setData(x, measured - model, connect="finite")
        if unscored is not None and len(unscored[0]):
            ux, uf = pieces(unscored[0], unscored[1], breaks=unscored[2])
            self.unscored.setData(ux, uf, connect="finite")
        else:
            self.unscored.setData([], [])
        self.top.enableAutoRange()
        self.bottom.enableAutoRange()

    def clear(self) -> None:
        for c in (self.measured, self.model, self.residual, self.unscored):
            c.setData([], [])

    def curve_lengths(self) -> tuple[int, int, int]:
        """Points on screen per curve (measured, model, residual); for tests."""
        out = []
        for c in (self.measured, self.model, self.residual):
            y = c.getData()[1]
            out.append(0 if y is None else int(np.isfinite(y).sum()))
        return tuple(out)


class HistoryChart(pg.PlotWidget):
    """Error history as bars: training RMSE and validation RMSE per step of added effects."""

    def __init__(self, parent=None):
        super().__init__(parent)
        styled_plot(self.getPlotItem(), left="RMSE [N]", title="error history")
        # two columns at the top right, above the headroom left over the bars and their labels
        self.getPlotItem().addLegend(offset=(-5, 5), colCount=2)
        self._bars: list = []
        self.values: list[float] = []          # validation RMSE per entry, as shown

    def set_history(self, labels, train_rmse, validation_rmse) -> None:
        plot = self.getPlotItem()
        for b in self._bars:
            plot.removeItem(b)
        if plot.legend is not None:
            plot.legend.clear()
        n = len(labels)
        x = np.arange(n, dtype=float)
        train = pg.BarGraphItem(x=x - 0.18, height=np.asarray(train_rmse, float), width=0.34,
                                brush=(160, 160, 160), name="training RMSE")
        valid = pg.BarGraphItem(x=x + 0.18, height=np.asarray(validation_rmse, float),
                                width=0.34, brush=(31, 119, 180), name="validation")
        self._bars = [train, valid]
        for b in self._bars:
            plot.addItem(b)         # named items join the legend by themselves
        for xi, v in zip(x, validation_rmse):
            if np.isfinite(v):
                label = pg.TextItem(f"{v:.2f} N", color=(31, 119, 180), anchor=(0.5, 1.0))
                label.setPos(xi + 0.18, float(v))
                plot.addItem(label)
                self._bars.append(label)
        plot.getAxis("bottom").setTicks([[(float(i), str(lab)) for i, lab in enumerate(labels)]])
        plot.setXRange(-0.6, max(n - 0.4, 0.6))
        top = max([0.0] + [float(v) for v in list(train_rmse) + list(validation_rmse)
                           if np.isfinite(v)])
        plot.setYRange(0.0, 1.45 * top if top > 0 else 1.0)
        self.values = [float(v) for v in validation_rmse]


class BarChart(pg.PlotWidget):
    """Horizontal-label bar chart of one value per name (e.g. candidate validation RMSE)."""

    def __init__(self, left: str = "", title: str = "", parent=None):
        super().__init__(parent)
        styled_plot(self.getPlotItem(), left=left, title=title)
        self._bar: pg.BarGraphItem | None = None

    def set_bars(self, labels, values, highlight: int | None = None) -> None:
        plot = self.getPlotItem()
        if self._bar is not None:
            plot.removeItem(self._bar)
        values = np.asarray(values, float)
        brushes = [pg.mkBrush(214, 39, 40) if i == highlight else pg.mkBrush(160, 160, 160)
                   for i in range(len(values))]
        self._bar = pg.BarGraphItem(x=np.arange(len(values)), height=values, width=0.6,
                                    brushes=brushes)
        plot.addItem(self._bar)
        plot.getAxis("bottom").setTicks([[(float(i), str(lab)) for i, lab in enumerate(labels)]])


class MapImage(pg.PlotWidget):
    """A 2-D map (e.g. mean residual over the displacement–velocity plane) with a colour bar."""

    def __init__(self, xlabel: str, ylabel: str, parent=None):
        super().__init__(parent)
        styled_plot(self.getPlotItem(), left=ylabel, bottom=xlabel)
        self.image = pg.ImageItem()
        self.addItem(self.image)
        self.bar = pg.ColorBarItem(colorMap=pg.colormap.get("CET-D1"), label="residual [N]",
                                   interactive=False)
        self.bar.setImageItem(self.image, insert_in=self.getPlotItem())

    def set_map(self, x_edges, y_edges, values) -> None:
        vals = np.nan_to_num(np.asarray(values, float), nan=0.0)
        lim = float(np.max(np.abs(vals))) or 1.0
        self.image.setImage(vals, autoLevels=False)
        self.bar.setLevels((-lim, lim))
        x0, x1, y0, y1 = float(x_edges[0]), float(x_edges[-1]), float(y_edges[0]), float(y_edges[-1])
        from PySide6.QtCore import QRectF
        self.image.setRect(QRectF(x0, y0, x1 - x0, y1 - y0))
        self.getPlotItem().autoRange()


def export_widget(widget, path) -> Path:
    """Save a plot widget as PNG (a grab of what is on screen) or SVG (vector, via the scene)."""
    path = Path(path)
    if path.suffix.lower() == ".svg":
        # QSvgGenerator renders the widget's painting as vector paths (pyqtgraph 0.14's
        # SVGExporter cannot parse the path data Qt 6 writes)
        from PySide6.QtCore import QRect, QSize
        from PySide6.QtGui import QPainter
        from PySide6.QtSvg import QSvgGenerator
        gen = QSvgGenerator()
        gen.setFileName(str(path))
        size = widget.size()
        gen.setSize(QSize(size.width(), size.height()))
        gen.setViewBox(QRect(0, 0, size.width(), size.height()))
        gen.setTitle("damper workbench plot")
        painter = QPainter()
        if not painter.begin(gen):
            raise OSError(f"cannot write {path}")
        try:
            widget.render(painter)
        finally:
            painter.end()
    else:
        if not widget.grab().save(str(path)):
            raise OSError(f"cannot write {path}")
    return path


class QtSvgExporter(Exporter):
    """The SVG entry of pyqtgraph's right-click "Export…" dialog, written by `export_widget`
    (the whole view the item is in)."""

    Name = "SVG vector graphics (Qt)"

    def parameters(self):
        return None

    def export(self, fileName=None, toBytes=False, copy=False):
        if fileName is None:
            self.fileSaveDialog(filter=["*.svg"])
            return
        export_widget(self.getScene().views()[0], Path(fileName).with_suffix(".svg"))


def use_qt_svg_export() -> None:
    """Put `QtSvgExporter` in the export dialog in place of pyqtgraph's failing SVGExporter."""
    Exporter.Exporters[:] = [e for e in Exporter.Exporters
                             if e is not SVGExporter and e is not QtSvgExporter]
    QtSvgExporter.register()
