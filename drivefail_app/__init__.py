"""drivefail's Streamlit app, minus Streamlit: the view logic behind ``app.py`` and ``app_pages/``.

One job per module; only :mod:`.widgets` imports Streamlit, so everything else is plain Python
that tests and benchmarks import directly:

- :mod:`.analysis` — numbers per run (flags, hazard heads, rankings, curves, gains, gallery)
- :mod:`.mapgrid` — map geometry: projection, road outlines, points and cells by category
- :mod:`.present` — how things are shown: colours, labels, tooltips, sentences, tables, CSVs
- :mod:`.charts` — the plotly figures (reduction curves, a drive's signals)
- :mod:`.maps` — the pydeck and folium map objects of a map layer
- :mod:`.overlays` — OpenCV drawing of the frame strip overlays
- :mod:`.state` — the view state shared by the session and the URL
- :mod:`.memo` — the small thread-safe caches the per-run objects keep
- :mod:`.why` — the why-and-where pages' numbers: hotspots, causes, episodes (cached per run)
- :mod:`.hotmap` — the hotspot map's pydeck deck
- :mod:`.comparing` — the run comparison: cached comparisons, its map, curves and tables
- :mod:`.clips` — an episode as an MP4 clip with overlays
- :mod:`.widgets` — Streamlit: sidebar, bound widgets, caches, URL sync
- :mod:`.allocator` — the server process keeps the memory it frees (fast fresh arrays)
- :mod:`.startup` — what ``serve.py``'s server imports before it listens
- :mod:`.prepare` — ``python -m drivefail_app.prepare RUN``: a run's kept caches made ahead

``drivefail_core`` never imports this package.
"""

PAGE_FILES = {  # the app's pages (app.py's st.navigation), relative to app.py
    "overview": "app_pages/overview.py",
    "map": "app_pages/failure_map.py",
    "explorer": "app_pages/frame_explorer.py",
    "budget": "app_pages/budget.py",
    "hotspots": "app_pages/hotspots.py",
    "causes": "app_pages/causes.py",
    "episodes": "app_pages/episodes.py",
    "compare": "app_pages/compare.py",
    "build": "app_pages/build_demo.py",
}
