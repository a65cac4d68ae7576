"""The import's one error type."""


class ModelImportError(ValueError):
    """An imported model cannot be read or is outside what is supported."""
