"""Monte-Carlo with every control period in generated C (sls_scenario(backend="c-period")): the sample's
parameters are inputs of one C function, and the rollouts equal the XLA study's."""

import jax
import numpy as np
import pytest

from jaxaero import codegen
from jaxaero.studies import montecarlo as mc
from jaxaero.thesis import sls_studies as sls

pytestmark = pytest.mark.skipif(not codegen.compiler_available(), reason="no C compiler on this machine")


@pytest.mark.parametrize("kind, ref", [("QSF_0", "c"), ("GC", "xla")])
def test_c_period_study_equals_reference(kind, ref):
    """QSF_0 against the C-QSF-in-XLA-loop study (itself equal to XLA: test_qsf_codegen and the 7,500-
    scenario comparison in docs/results/studies.md; much cheaper to compile here), GC against
    XLA."""
    kw = dict(t_final=1.0, dt=1e-3, control_dt=0.01, integral="scaled")
    samp = sls.sls_sampler()
    key = jax.random.PRNGKey(4)
    a = mc.montecarlo(sls.sls_scenario(kind, backend="c-period", **kw), samp, 6, key, chunk=6, progress=False)
    b = mc.montecarlo(sls.sls_scenario(kind, backend=ref, **kw), samp, 6, key, chunk=6, progress=False)
    for k in ("rmse", "peak_error", "ss_error", "peak_input"):
        np.testing.assert_allclose(a.metrics[k], b.metrics[k], rtol=1e-10, atol=1e-12, err_msg=k)
    for k in ("diverged", "singular"):
        np.testing.assert_array_equal(a.metrics[k], b.metrics[k])
    assert np.ptp(b.metrics["rmse"]) > 1e-3  # the samples differ
