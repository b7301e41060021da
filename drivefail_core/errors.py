"""The one exception type for errors a user can cause (bad files, bad arguments)."""


class DrivefailError(Exception):
    """A user-caused error. The message names the file, the column or row, and what was expected.

    The CLI prints it as one line and exits 1; the app shows it with ``st.error``.
    """
