"""The config shipped with epsrig (installed as the package `epsrig._config`, see setup.py): data
only. A lab's own ./config/ (or `--config DIR`, $EPSRIG_CONFIG_DIR) overrides it file by file."""
