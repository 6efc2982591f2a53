"""Build configuration that pyproject.toml cannot state: the studies as package data.

Everything else is in pyproject.toml. The figure studies live in the repository's
top-level ``studies/`` folder (their place is fixed: the README and the sweep files name
``studies/...``); they are installed as the data-only package ``toolkit.studies`` so that
``desn reproduce`` finds them from any folder after ``pip install .``
(``toolkit.reproduce.default_studies_dir``). A declarative ``packages.find`` cannot add a
package that lives outside ``toolkit/``, hence this file.
"""

from setuptools import find_packages, setup

setup(
    packages=find_packages(include=["toolkit", "toolkit.*"]) + ["toolkit.studies"],
    package_dir={"toolkit.studies": "studies"},
    package_data={"toolkit": ["py.typed", "templates/*.j2"],
                  "toolkit.studies": [f"**/*.{ext}" for ext in ("toml", "py", "md", "json", "jsonl", "png", "txt", "gz", "csv")]},
    exclude_package_data={"toolkit.studies": ["**/__pycache__/*"]},
)
