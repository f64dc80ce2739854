"""The cross-check folder the build writes: fmpy's own checker, and the FMU against it."""

import numpy as np
import pytest

from valve_tools.packaging import cross_check


@pytest.fixture(scope="module")
def model_dir(valve_fmu, tmp_path_factory):
    return cross_check.write_cross_check(valve_fmu, tmp_path_factory.mktemp("xc"))


def test_fmpys_cross_check_validator_accepts_the_folder(model_dir):
    from fmpy.cross_check.validate_vendor_repo import validate_test_fmu
    assert model_dir.parts[-7:] == ("fmus", "2.0", "cs", "linux64", "poppet-valve-fmu",
                                    "0.1.0", "PoppetValve")
    assert validate_test_fmu(str(model_dir)) == []
    assert {p.name for p in model_dir.iterdir()} == {
        "PoppetValve.fmu", "PoppetValve_in.csv", "PoppetValve_ref.csv", "PoppetValve_ref.opt",
        "ReadMe.md"}


def test_the_fmu_reproduces_its_reference_results(model_dir):
    from fmpy import simulate_fmu
    from fmpy.util import read_csv, read_ref_opt_file, validate_result
    opts = read_ref_opt_file(str(model_dir / "PoppetValve_ref.opt"))
    reference = read_csv(str(model_dir / "PoppetValve_ref.csv"))
    inputs = read_csv(str(model_dir / "PoppetValve_in.csv"))
    result = simulate_fmu(str(model_dir / "PoppetValve.fmu"), start_time=opts["StartTime"],
                          stop_time=opts["StopTime"], output_interval=opts["StepSize"],
                          input=inputs, output=list(cross_check.REFERENCE_OUTPUTS))
    assert validate_result(result, reference, stop_time=opts["StopTime"]) == 0
    # and more than the tube: the same numbers to round-off, a whole opening
    np.testing.assert_allclose(result["x"], reference["x"], rtol=1e-12, atol=1e-15)
    assert reference["x_max"][-1] == 0.03 and set(reference["phase"]) == {0, 1, 2, 3}
