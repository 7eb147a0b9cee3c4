# SPDX-License-Identifier: Apache-2.0
"""The named models' store: install from a folder and from a loopback HTTP server, pinned checksums, refusals."""

import functools
import http.server
import shutil
import threading

import pytest

from cnn_fct_tracker.cli import main
from cnn_fct_tracker.core import model_store
from cnn_fct_tracker.core.detection.detectors import DetectorConfig, ModelLoadError, create_detector
from cnn_fct_tracker.core.model_files import readable_model
from test.conftest import shared_root

SHARED_MODELS = shared_root() / "models"
needs_models = pytest.mark.skipif(not (SHARED_MODELS / "yolox_nano.onnx").is_file(),
                                  reason=f"{SHARED_MODELS} has no models (../shared, or CNN_FCT_SHARED)")


@pytest.fixture
def store(tmp_path, monkeypatch):
    folder = tmp_path / "store"
    monkeypatch.setenv(model_store.STORE_ENV, str(folder))
    return folder


def test_the_store_folder_is_the_variable_else_the_xdg_cache(tmp_path, monkeypatch):
    monkeypatch.delenv(model_store.STORE_ENV, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    assert model_store.store_dir() == tmp_path / "cache" / "cnn_fct_tracker" / "models"
    monkeypatch.setenv(model_store.STORE_ENV, str(tmp_path / "mine"))
    assert model_store.store_dir() == tmp_path / "mine"


def test_a_name_that_is_not_installed_is_one_error_naming_the_install_command(store):
    with pytest.raises(ModelLoadError, match=r"model 'yolox_nano' is not installed; install it with cnn-fct models "
                                             r"install --from DIR\|URL") as error:
        create_detector(DetectorConfig(backend="onnx", model_path="yolox_nano"))
    assert str(store) in str(error.value)
    with pytest.raises(ModelLoadError, match="neither a file nor a known model name"):
        readable_model("yolox_tiny", (".onnx",))


def _fake_source(folder, content=b"not the network"):
    folder.mkdir()
    for item in model_store.KNOWN_MODELS["yolox_nano"].files:
        (folder / item.name).write_bytes(content)
    return folder


def test_a_file_whose_checksum_is_not_the_pinned_one_is_refused_and_the_store_left_unchanged(store, tmp_path):
    source = _fake_source(tmp_path / "source")
    with pytest.raises(model_store.ModelStoreError, match="yolox_nano.onnx has SHA-256 .* not the pinned e8af0749"):
        model_store.install(str(source), ["yolox_nano"])
    assert not store.exists()  # no partial file, nothing installed, not even the folder it made
    store.mkdir()
    with pytest.raises(model_store.ModelStoreError, match="not the pinned"):
        model_store.install(str(source), ["yolox_nano"])
    assert store.is_dir() and not any(store.iterdir())  # a store that was there stays
    assert main(["models", "install", "--from", str(source), "yolox_nano"]) == 2
    with pytest.raises(model_store.ModelStoreError, match="unknown model nope"):
        model_store.install(str(source), ["nope"])
    with pytest.raises(model_store.ModelStoreError, match="not a folder or an http"):
        model_store.install(str(tmp_path / "missing"))


def test_a_store_that_is_a_file_is_refused_naming_it_by_list_and_install(store, tmp_path, capsys):
    store.write_text("not a folder")
    for argv in (["models", "list"], ["models", "install", "--from", str(_fake_source(tmp_path / "source"))]):
        assert main(argv) == 2
        captured = capsys.readouterr()
        assert captured.out == "" and f"model store {store} is not a folder" in captured.err
        assert model_store.STORE_ENV in captured.err and "Traceback" not in captured.err
    assert store.read_text() == "not a folder"


@needs_models
def test_install_from_the_folder_then_every_loader_takes_the_name(store, capsys):
    assert main(["models", "install", "--from", str(SHARED_MODELS)]) == 0
    assert f"installed {store / 'yolox_nano.onnx'} from {SHARED_MODELS}" in capsys.readouterr().out
    (store.parent / "empty").mkdir()  # a second install keeps the verified files: it does not read the source
    assert main(["models", "install", "--from", str(store.parent / "empty"), "yolox_nano"]) == 0
    assert capsys.readouterr().out == f"already installed {store / 'yolox_nano.onnx'} (SHA-256 as pinned; " \
                                      f"{store.parent / 'empty'} not read)\n"
    assert {row["name"]: row["installed"] for row in model_store.listing()} == \
        {"yolox_nano": True, "osnet_x0_25_msmt17": True, "yolo_fastest": True, "cnn_svm_pretrained": False,
         "cnn_svm_synthetic": False}
    assert readable_model("yolox_nano", (".onnx",)) == store / "yolox_nano.onnx"
    detector = create_detector(DetectorConfig(backend="onnx", model_path="yolox_nano"))
    assert detector is not None
    assert main(["models", "list"]) == 0
    assert f"yolox_nano           {store / 'yolox_nano.onnx'}" in capsys.readouterr().out
    (store / "yolox_nano.onnx").write_bytes(b"changed")  # a damaged file is not "installed"
    assert not {row["name"]: row["installed"] for row in model_store.listing()}["yolox_nano"]


@needs_models
def test_install_from_a_loopback_http_server(store, tmp_path):
    served = tmp_path / "served"
    shutil.copytree(SHARED_MODELS, served)
    handler = functools.partial(http.server.SimpleHTTPRequestHandler, directory=str(served))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        url = f"http://127.0.0.1:{server.server_address[1]}/"
        paths = model_store.install(url, ["osnet_x0_25_msmt17", "yolox_nano"])
        assert [p.name for p in paths] == ["osnet_x0_25_msmt17.onnx", "yolox_nano.onnx"]
        with pytest.raises(model_store.ModelStoreError, match="cannot download yolo-fastest-1.1_body.cfg"):
            (served / "yolo-fastest-1.1_body.cfg").unlink()
            model_store.install(url, ["yolo_fastest"])
    finally:
        server.shutdown()
        server.server_close()
    assert model_store.installed_path("yolox_nano") == store / "yolox_nano.onnx"
    assert model_store.installed_path("yolo_fastest") is None
