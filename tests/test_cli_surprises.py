"""The small surprises of issue 18: ``data show`` draws the dataset that exists (or says which one it
builds and how long) into the working folder; progress off a terminal is a line, not silence."""

import io

import torch

from meshret.cli.main import main


def test_data_show_draws_the_existing_dataset_into_the_working_folder(tiny_data_root, tmp_path, monkeypatch,
                                                                       capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("MESHRET_DATA", str(tiny_data_root))
    built = [p.parent for p in tiny_data_root.glob("*/index.json")]
    assert main(["data", "show", "--workers", "1"]) == 0
    out = capsys.readouterr().out
    assert f"dataset: {built[-1]}" in out and "4 bodies x 1 variations" in out
    assert sorted(p.name for p in tmp_path.iterdir()) == ["data_contact_sheet.png"]  # no ./docs/
    assert len(list(tiny_data_root.glob("*/index.json"))) == len(built)  # nothing new built


def test_data_show_without_a_dataset_says_what_it_builds(tmp_path, monkeypatch, capsys):
    import meshret.procedural.build as procedural
    from meshret.errors import MeshretError

    seen = {}

    def stop(cfg, root, **kw):
        seen["cfg"] = cfg
        raise MeshretError("stopped before building")

    monkeypatch.setattr(procedural, "build_procedural", stop)
    monkeypatch.chdir(tmp_path)
    assert main(["data", "show", "--root", str(tmp_path / "empty")]) == 2
    out = capsys.readouterr().out
    assert "no dataset in" in out and "recipe=quickstart" in out and "min" in out
    assert (seen["cfg"].n_characters, seen["cfg"].variations) == (12, 2)  # the quickstart recipe's dataset
    assert not any(tmp_path.iterdir())


def test_progress_off_a_terminal_prints_lines(monkeypatch):
    import meshret.progress as progress

    clock = iter(range(0, 1000, 3))
    monkeypatch.setattr(progress.time, "monotonic", lambda: next(clock))
    buf = io.StringIO()
    for _ in progress.progress_bar(range(4), desc="meshret work", file=buf):
        pass
    lines = buf.getvalue().splitlines()
    assert lines and all(ln.startswith("meshret work: ") for ln in lines)
    assert "\r" not in buf.getvalue()
    assert lines[-1].startswith("meshret work: 4/4 it (100 %)")


def test_dataset_build_reports_a_line_per_body_off_a_terminal(tmp_path, monkeypatch, capsys):
    """`meshret fit` on a fresh cache spends minutes building the dataset: off a terminal each finished
    body is a line of its own (tqdm wrote carriage returns: nothing readable until the end)."""
    import meshret.procedural.build as build
    import meshret.progress as progress

    clock = iter(range(0, 1000, 6))  # 6 s per body: more than the 5 s between lines
    monkeypatch.setattr(progress.time, "monotonic", lambda: next(clock))
    monkeypatch.setattr(build, "build_body", lambda *job: {"name": f"body{job[0]}", "clips": 7})
    build.build_procedural(build.ProceduralConfig(n_characters=3, variations=1), tmp_path, workers=1, progress=True)
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert "\r" not in err and len(lines) == 3 and all(ln.startswith("meshret data make: ") for ln in lines)
    assert lines[-1].startswith("meshret data make: 3/3 body (100 %)") and lines[-1].endswith("[body2: 7 clips]")


def test_a_resumed_builds_progress_starts_at_the_bodies_done_and_paces_the_rest_on_this_call(monkeypatch):
    """Resuming with 6 of 10 bodies built, 6 s for the next: 7/10 and 18 s left (3 more at 6 s), not the
    1 s that counting the 6 earlier bodies as done in this call's time would promise."""
    import meshret.progress as progress

    clock = iter([0.0, 6.0, 6.0])
    monkeypatch.setattr(progress.time, "monotonic", lambda: next(clock))
    buf = io.StringIO()
    bar = progress.LineProgress(total=10, initial=6, desc="meshret data make", every=5, file=buf, unit="body")
    bar.update(1)
    assert buf.getvalue().startswith("meshret data make: 7/10 body (70 %), 6 s elapsed, ~18 s left"), buf.getvalue()


def test_progress_on_a_terminal_is_tqdm():
    import meshret.progress as progress

    class Tty(io.StringIO):
        def isatty(self):
            return True

    bar = progress.progress_bar(range(2), desc="x", file=Tty())
    assert type(bar).__module__.startswith("tqdm")
    bar.close()


def test_fit_off_a_terminal_prints_plain_progress_lines(monkeypatch):
    """Off a terminal `meshret fit` replaces Lightning's bar by a line every few seconds and one per epoch."""
    from types import SimpleNamespace

    import meshret.training as training

    clock = iter(range(0, 1000, 2))  # 2 s per call
    monkeypatch.setattr(training.time, "monotonic", lambda: next(clock))
    buf = io.StringIO()
    cb = training.make_line_progress_callback(every=5, file=buf)
    progress = SimpleNamespace(total=SimpleNamespace(processed=0))
    trainer = SimpleNamespace(callback_metrics={"train/loss": torch.tensor(0.5)}, max_epochs=2, current_epoch=0,
                              num_training_batches=6,
                              fit_loop=SimpleNamespace(epoch_loop=SimpleNamespace(batch_progress=progress)))
    cb.on_train_start(trainer, None)
    for epoch in range(2):
        trainer.current_epoch = epoch
        for b in range(6):
            progress.total.processed += 1
            cb.on_train_batch_end(trainer, None, None, None, b)
        cb.on_train_epoch_end(trainer, None)
    lines = buf.getvalue().splitlines()
    assert "\r" not in buf.getvalue() and all(ln.startswith("meshret fit: epoch ") for ln in lines)
    assert lines[0].startswith("meshret fit: epoch 1/2, batch 3/6 (batches trained 3), loss 0.5000, ")
    assert lines[-1].startswith("meshret fit: epoch 2/2 done (batches trained 12), loss 0.5000, ")
    assert lines[-1].endswith(" s elapsed")
    assert 4 <= len(lines) <= 8
