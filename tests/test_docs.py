"""The documentation site stays in step with the package (fast checks; CI also builds it)."""

import re
import tomllib


def test_every_module_has_an_api_page(root):
    # a module is a file of the package or a subpackage (rodopt/continuation/, documented by its __init__)
    modules = sorted([p.stem for p in (root / "rodopt").glob("*.py") if p.stem != "__init__"] +
                     [p.parent.name for p in (root / "rodopt").glob("*/__init__.py")])
    index = (root / "docs" / "api" / "index.rst").read_text()
    listed = re.findall(r"^   (\w+)$", index.split("Modules\n-------", 1)[1], re.M)
    assert sorted(listed) == modules
    for m in modules:
        page = (root / "docs" / "api" / f"{m}.rst").read_text()
        assert f".. automodule:: rodopt.{m}" in page


def test_readme_is_short_and_its_doc_links_exist(root):
    text = (root / "README.md").read_text()
    assert len(text.splitlines()) <= 200
    links = re.findall(r"\]\((docs/[^)#]+)\)", text)
    assert links
    for link in links:
        assert (root / link).exists(), link


def test_ci_builds_the_docs_as_documented(root):
    cmd = "pip install '.[docs]' && sphinx-build -W --keep-going -b html docs docs/_build/html"
    assert cmd in (root / ".ci" / "run").read_text().splitlines()
    assert cmd in (root / "README.md").read_text()
    extras = tomllib.loads((root / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    assert {"sphinx", "numpydoc", "sphinx-gallery"} <= {re.split(r"[<>=!~ ]", d)[0] for d in extras["docs"]}


def test_gallery_examples_use_no_relative_config_paths(root):
    # sphinx-gallery runs each example in a temporary folder
    for ex in (root / "docs" / "examples").glob("plot_*.py"):
        assert "configs/" not in re.sub(r'""".*?"""', "", ex.read_text(), flags=re.S), ex.name


def _keys(model, prefix=""):
    for name, field in model.model_fields.items():
        sub = field.annotation
        if isinstance(sub, type) and hasattr(sub, "model_fields"):
            yield from _keys(sub, f"{prefix}{name}.")
        else:
            yield prefix + name


def test_configuration_reference_lists_every_key(root):
    from rodopt.config import Config
    page = (root / "docs" / "user_guide" / "configuration.rst").read_text()
    missing = [k for k in _keys(Config) if f"``{k}``" not in page]
    assert not missing, f"docs/user_guide/configuration.rst does not document {missing}"
