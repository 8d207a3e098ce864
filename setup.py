"""Packaging that pyproject.toml cannot say: the repository's top-level config/ folder (the default
rig, EPS and procedure TOML files, the DBC and the EDS files) ships inside the wheel as the package
`epsrig._config`, read with importlib.resources (`epsrig.config.default_config_dir`), never as a
top-level `config` package in site-packages. Everything else is in pyproject.toml."""

from setuptools import find_packages, setup

CODE = ["epsrig*", "rig*", "estimator*", "identification*", "procedures*", "benchmarks*"]

setup(
    # config/procedures holds data only; named as a package so that setuptools ships it knowingly
    packages=find_packages(include=CODE) + ["epsrig._config", "epsrig._config.procedures"],
    package_dir={"epsrig._config": "config"},
    package_data={"epsrig._config": ["*.toml", "*.dbc", "*.eds"], "epsrig._config.procedures": ["*.toml"]},
)
