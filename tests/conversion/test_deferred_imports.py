"""LeRobot's dataset modules imported without transformers (`deferred_imports`): a conversion never loads it,
LeRobot's tokenizer step still builds a real tokenizer afterwards, and whatever else asks for transformers
while the stand-in is registered (another name, a submodule, another thread) gets the real one.

Each case runs in a fresh interpreter: they are about what `sys.modules` holds."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

from fixtures.sources import TOPIC_MAP, make_bags

pytestmark = pytest.mark.timeout(300)


def write_tree(root, files: dict[str, str]) -> str:
    """Write `files` ({relative path: text}) under `root`; returns `root` as the argument the scripts take."""
    for rel, text in files.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_text(text)
    return str(root)


def run_in(root: str, code: str) -> str:
    """`run(code)` with `root` first on sys.path (and as sys.argv[1])."""
    return run("import sys\nsys.path.insert(0, sys.argv[1])\n" + textwrap.dedent(code), root)


def assert_in_order(out: str, *lines: str) -> None:
    at = [out.splitlines().index(line) for line in lines]
    assert at == sorted(at), out


def run(code: str, *args: str) -> str:
    r = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code), *args], capture_output=True, text=True, timeout=280
    )
    assert r.returncode == 0, r.stderr[-3000:]
    return r.stdout


def test_lerobot_datasets_import_without_transformers_and_the_tokenizer_step_still_works(tmp_path):
    out = run(
        """
        import sys
        from gfvla_conversion.lerobot_changes.deferred_imports import DeferredName, import_deferring
        import_deferring("lerobot.datasets")
        import lerobot.processor.tokenizer_processor as tp
        assert "transformers" not in sys.modules, "transformers was imported"
        assert isinstance(tp.AutoTokenizer, DeferredName) and isinstance(tp.AutoProcessor, DeferredName)

        # a tiny word-level tokenizer saved to disk, loaded by LeRobot's step through the deferred name
        from tokenizers import Tokenizer, models, pre_tokenizers
        tok = Tokenizer(models.WordLevel({"[UNK]": 0, "[PAD]": 1, "pick": 2, "the": 3, "cube": 4}, unk_token="[UNK]"))
        tok.pre_tokenizer = pre_tokenizers.Whitespace()
        from transformers import PreTrainedTokenizerFast
        assert type(sys.modules["transformers"]).__name__ == "_LazyModule"  # the real one, after the import
        PreTrainedTokenizerFast(tokenizer_object=tok, unk_token="[UNK]", pad_token="[PAD]").save_pretrained(sys.argv[1])
        step = tp.TokenizerProcessorStep(tokenizer_name=sys.argv[1], max_length=6)
        import transformers
        assert isinstance(step.input_tokenizer, transformers.PreTrainedTokenizerBase)
        assert isinstance(step.input_tokenizer, tp.AutoTokenizer.from_pretrained(sys.argv[1]).__class__)
        ids = step.input_tokenizer("pick the cube", padding="max_length", max_length=6)["input_ids"]
        assert ids == [2, 3, 4, 1, 1, 1], ids
        assert tp.AutoTokenizer.from_pretrained == transformers.AutoTokenizer.from_pretrained
        print("ok", repr(tp.AutoTokenizer))
    """,
        str(tmp_path / "tok"),
    )
    assert "ok <transformers.AutoTokenizer, imported>" in out


def test_other_requests_during_the_import_get_the_real_transformers(tmp_path):
    # A module imported through the stand-in that also asks for another name and a submodule, while another
    # thread asks for a third name: all three are the real objects, the two deferred names stay deferred.
    (tmp_path / "probe_mod.py").write_text(
        textwrap.dedent("""
        import sys, threading
        from transformers import AutoProcessor, AutoTokenizer
        STAND_IN = type(sys.modules["transformers"]).__name__
        got = {}
        def other_thread():
            from transformers import PreTrainedTokenizerBase
            got["thread"] = PreTrainedTokenizerBase
        t = threading.Thread(target=other_thread)
        t.start()
        t.join()
        import transformers.utils.versions as versions
        from transformers import __version__ as VERSION
    """)
    )
    out = run_in(
        str(tmp_path),
        """
        from gfvla_conversion.lerobot_changes.deferred_imports import DeferredName, import_deferring
        probe = import_deferring("probe_mod")
        assert probe.STAND_IN == "_StandIn", probe.STAND_IN
        import transformers
        assert type(transformers).__name__ == "_LazyModule"
        assert probe.got["thread"] is transformers.PreTrainedTokenizerBase
        assert probe.versions is sys.modules["transformers.utils.versions"]
        assert probe.VERSION == transformers.__version__
        assert isinstance(probe.AutoTokenizer, DeferredName)
        assert probe.AutoTokenizer.register == transformers.AutoTokenizer.register
        print("ok")
    """,
    )
    assert "ok" in out


def test_a_failing_import_leaves_no_stand_in(tmp_path):
    (tmp_path / "broken_mod.py").write_text(
        "from transformers import AutoTokenizer\nraise RuntimeError('boom')\n"
    )
    run_in(
        str(tmp_path),
        """
        from gfvla_conversion.lerobot_changes.deferred_imports import import_deferring
        try:
            import_deferring("broken_mod")
        except RuntimeError as exc:
            assert str(exc) == "boom"
        else:
            raise AssertionError("the import's error was lost")
        assert "transformers" not in sys.modules and "broken_mod" not in sys.modules
        import transformers
        assert type(transformers).__name__ == "_LazyModule"
    """,
    )


def test_with_transformers_already_imported_nothing_is_deferred():
    run("""
        import sys, transformers
        from gfvla_conversion.lerobot_changes.deferred_imports import import_deferring
        import_deferring("lerobot.datasets")
        import lerobot.processor.tokenizer_processor as tp
        assert tp.AutoTokenizer is transformers.AutoTokenizer
    """)


def test_a_conversion_never_imports_transformers(tmp_path):
    bags = make_bags(tmp_path / "bags", n=2, duration=1.0)
    out = run(
        """
        import sys
        from pathlib import Path
        from gfvla_conversion.run.convert import ConvertOptions, convert
        s = convert(ConvertOptions("trials", [Path(sys.argv[1])], Path(sys.argv[2]), topic_map=Path(sys.argv[3]),
                                   progress=False))
        assert s.episodes == 2, s
        print("transformers imported:", "transformers" in sys.modules)
    """,
        str(bags),
        str(tmp_path / "out"),
        str(TOPIC_MAP),
    )
    assert "transformers imported: False" in out


def test_a_module_and_a_package_stood_in_for_run_only_when_used(tmp_path):
    # `heavy` (a module) and `heavypkg` (a package) print when their code runs; `probe` takes a name of each
    root = write_tree(
        tmp_path,
        {
            "heavy.py": "print('heavy ran')\nclass Thing:\n    x = 1\nOTHER = 2\n",
            "heavypkg/__init__.py": "print('heavypkg ran')\ndef make():\n    return 3\n",
            "heavypkg/sub.py": "VALUE = 4\n",
            "probe.py": "from heavy import Thing\nfrom heavypkg import make\nprint('probe ran')\n",
        },
    )
    out = run_in(
        root,
        """
        from gfvla_conversion.lerobot_changes.deferred_imports import DeferredName, import_deferring
        probe = import_deferring("probe", {"heavy": frozenset({"Thing"}), "heavypkg": frozenset({"make"})})
        assert "heavy" not in sys.modules and "heavypkg" not in sys.modules
        assert isinstance(probe.Thing, DeferredName) and isinstance(probe.make, DeferredName)
        print("before use")
        assert probe.Thing.x == 1 and probe.make() == 3
        import heavy, heavypkg
        assert isinstance(heavy.Thing(), probe.Thing) and issubclass(heavy.Thing, probe.Thing)
        import heavypkg.sub
        assert heavypkg.sub.VALUE == 4
    """,
    )
    assert_in_order(out, "probe ran", "before use", "heavy ran")
    assert out.count("heavy ran") == 1 and out.count("heavypkg ran") == 1


def test_a_submodule_imported_during_the_import_is_the_real_one(tmp_path):
    root = write_tree(
        tmp_path,
        {
            "heavypkg/__init__.py": "def make():\n    return 3\n",
            "heavypkg/sub.py": "VALUE = 4\n",
            "probe2.py": "from heavypkg import make\nimport heavypkg.sub as sub\n",
        },
    )
    run_in(
        root,
        """
        from gfvla_conversion.lerobot_changes.deferred_imports import import_deferring
        probe = import_deferring("probe2", {"heavypkg": frozenset({"make"})})
        import heavypkg
        assert type(heavypkg).__name__ == "module" and probe.sub.VALUE == 4 and heavypkg.sub is probe.sub
        assert probe.make() == 3
    """,
    )


def test_a_conversion_only_process_imports_the_writer_without_torchvision():
    out = run("""
        import sys
        from gfvla_conversion.write import background_import
        background_import.conversion_only_process()
        background_import.writer_class()
        left_out = [m for m in ("torchvision", "torch._dynamo", "lerobot.transforms", "transformers", "diffusers")
                    if m in sys.modules]
        print("imported:", left_out)

        # what LeRobot took from the stand-ins still works, through the real modules
        from lerobot.configs.default import DatasetConfig
        from lerobot.datasets import factory, io_utils
        from lerobot.processor import hil_processor
        cfg = DatasetConfig(repo_id="x")
        import lerobot.transforms, torchvision.transforms, torchvision.transforms.functional
        assert type(cfg.image_transforms) is lerobot.transforms.ImageTransformsConfig
        assert isinstance(factory.ImageTransforms(cfg.image_transforms), lerobot.transforms.ImageTransforms)
        assert io_utils.transforms.ToTensor is torchvision.transforms.ToTensor
        assert hil_processor.F.crop is torchvision.transforms.functional.crop
        import importlib.util
        if importlib.util.find_spec("diffusers") is not None:  # lerobot[diffusion]: the scheduler through the real one
            import torch
            from lerobot.optim import schedulers
            opt = torch.optim.SGD([torch.nn.Parameter(torch.zeros(1))], lr=0.1)
            assert isinstance(schedulers.get_scheduler("constant", optimizer=opt), torch.optim.lr_scheduler.LambdaLR)
        print("ok")
    """)
    assert "imported: []" in out and "ok" in out


def test_the_library_keeps_lerobots_dataset_config_parsable():
    # gfvla used from Python (tests, notebooks) may train in the same process: there torchvision is imported
    # and LeRobot's DatasetConfig keeps its real field types, which draccus needs.
    run("""
        import sys
        from gfvla_conversion.write import background_import
        background_import.writer_class()
        assert "torchvision" in sys.modules
        import draccus
        from lerobot.configs.default import DatasetConfig
        cfg = draccus.parse(DatasetConfig, args=["--repo_id=x", "--image_transforms.enable=true"])
        assert cfg.image_transforms.enable is True
    """)


def test_the_gfvla_command_converts_without_torchvision_and_main_from_python_with_it(tmp_path):
    bags = make_bags(tmp_path / "bags", n=1, duration=1.0)
    for entry in ("console_main()", "main(sys.argv[1:])"):
        out = run(
            f"""
            import sys
            from gfvla_cli.main import console_main, main
            rc = {entry}
            print("rc", rc, "torchvision imported:", "torchvision" in sys.modules)
        """,
            "convert",
            "trials",
            str(bags),
            "--out",
            str(tmp_path / entry[:4]),
            "--map",
            str(TOPIC_MAP),
            "--no-progress",
        )
        imported = entry.startswith("main")
        assert f"rc 0 torchvision imported: {imported}" in out, out


def test_a_stood_in_submodule_is_bound_by_import_as_and_runs_only_when_used(tmp_path):
    root = write_tree(
        tmp_path,
        {
            "heavypkg/__init__.py": "print('heavypkg ran')\n",
            "heavypkg/sub/__init__.py": "print('heavypkg.sub ran')\n",
            "heavypkg/sub/leaf.py": "print('leaf ran')\nVALUE = 5\n",
            "probe3.py": "import heavypkg.sub.leaf as F\nfrom heavypkg import sub\nprint('probe ran')\n"
            "def value():\n    return F.VALUE\n",
        },
    )
    out = run_in(
        root,
        """
        from gfvla_conversion.lerobot_changes.deferred_imports import import_deferring
        none = frozenset()
        probe = import_deferring("probe3", {"heavypkg": none, "heavypkg.sub": none, "heavypkg.sub.leaf": none})
        assert not any(m.startswith("heavypkg") for m in sys.modules), sorted(sys.modules)
        print("before use")
        assert probe.value() == 5
        import heavypkg.sub.leaf
        assert heavypkg.sub.leaf.VALUE == 5 and probe.sub.leaf is heavypkg.sub.leaf
    """,
    )
    assert_in_order(out, "probe ran", "before use", "leaf ran")
    assert out.count("heavypkg ran") == 1 and out.count("leaf ran") == 1


def test_no_stand_in_for_a_submodule_of_a_package_imported_for_real(tmp_path):
    root = write_tree(
        tmp_path,
        {
            "realpkg/__init__.py": "",
            "realpkg/sub.py": "VALUE = 6\n",
            "probe4.py": "import realpkg.sub as S\nKIND = type(S).__name__\n",
        },
    )
    run_in(
        root,
        """
        import realpkg
        from gfvla_conversion.lerobot_changes.deferred_imports import import_deferring
        probe = import_deferring("probe4", {"realpkg": frozenset(), "realpkg.sub": frozenset()})
        assert probe.KIND == "module" and probe.S.VALUE == 6, probe.KIND
    """,
    )
