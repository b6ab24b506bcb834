"""The two commands of the Makefile install what they say (``make -n -B`` prints every command)."""

import subprocess


def commands(repo_root, target):
    done = subprocess.run(["make", "-n", "-B", target], cwd=repo_root, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return done.stdout


def test_make_demo_installs_h4lo_and_its_plugins_but_not_the_example_plugin(repo_root):
    demo = commands(repo_root, "demo")
    assert "pip install -q -e '.[test,dask]'" in demo and "./plugins/h4lo-kiss-icp" in demo
    assert "plugin-template" not in demo  # a user's environment gets no 'kmeans' states plugin


def test_make_test_installs_and_tests_the_example_plugin(repo_root):
    test = commands(repo_root, "test")
    assert "pip install -q -e ./examples/plugin-template" in test
    assert "examples/plugin-template/tests" in test
