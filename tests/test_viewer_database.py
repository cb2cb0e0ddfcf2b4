"""The viewer's Database folder without a browser (a ViserTab speaks viser's protocol): Fill
database stores the learned CMPs, the Generalise checkbox reaches the engine and follows it, a
dragged target's TP charts carry the predicted band."""

from __future__ import annotations

import numpy as np
from support import ViserTab, fast, poll
from test_database_api import MID

from app.engine import commands as c
from app.engine.engine import Engine
from app.store.lab_database import LabDatabase
from app.viewer.viewer import Viewer


def test_fill_database_and_generalise_from_a_tab(tmp_path):
    """A tab presses Fill database (before learning: nothing stored, said; after: 4 rows), ticks
    Generalise (the engine's switch; a REST-like change back shows in the checkbox) and drags a
    target: it is predicted and joint 1's chart gets a band of positive width."""
    settings = fast(viewer=True, n_targets=4)
    db = LabDatabase(tmp_path / "cmps.sqlite")
    engine = Engine(settings, predictor=db)
    engine.start()
    viewer = Viewer(engine, settings, database=db)
    viewer.start()
    tab = ViserTab(viewer.port)
    try:
        panel = viewer.database_panel
        tab.click("Fill database")
        tab.wait(lambda: "Nothing learned to store yet" in panel.status.content)
        for _ in range(8):
            engine.call(c.Step())
        tab.click("Fill database")
        tab.wait(lambda: "Stored 4 CMPs" in panel.status.content)
        assert db.read(lambda d: d.count()) == 4
        tab.set("GuiCheckboxMessage", "Generalise", True)
        tab.wait(lambda: engine.snapshot().generalise)
        tab.drag("/targets/t0", [(MID[0], MID[1], 0.0)])
        tab.wait(lambda: engine.snapshot().generalised[0] is not None)
        chart = viewer.plots.tp[0]
        poll(lambda: chart.bands is not None, timeout=10)
        width = np.asarray(chart.data[5]) - np.asarray(chart.data[6])
        assert width.min() > 0 and all(np.isfinite(col).all() for col in chart.data)  # uPlot draws no NaN chart
        # before its first execution: the prediction drawn, no previous execution nor its ideal yet
        assert [s.get("show", True) for s in chart.series[2:]] == [False, False, True, True, True]
        engine.call(c.Configure(generalise=False))
        poll(lambda: panel.generalise.value is False, timeout=10)
    finally:
        tab.close()
        viewer.stop()
        engine.stop()
        db.close()
