"""drivefail's server: ``streamlit run serve.py`` serves ``app.py`` (which ``streamlit run app.py``
serves too) and, before it accepts a browser, imports what the pages import
(``drivefail_app.startup``): the first page a browser opens does not wait on those imports."""
from contextlib import asynccontextmanager
from pathlib import Path

import streamlit as st


@asynccontextmanager
async def lifespan(app):
    from drivefail_app.startup import preload

    preload()  # before the server listens: a few hundred ms of start-up, once
    yield


app = st.App(Path(__file__).with_name("app.py"), lifespan=lifespan)
