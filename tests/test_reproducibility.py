"""Reruns on another machine: what a run records of the CPU it ran on."""

from torchrl_actionspaces.runs import cpu_info


def test_cpu_info_reads_the_model_and_its_vector_extensions(tmp_path):
    """The first processor's model name and its fma/avx* flags, in /proc/cpuinfo's order."""
    cpuinfo = tmp_path / "cpuinfo"
    first = "model name\t: AMD EPYC\nflags\t\t: fpu sse2 fma avx sse4a avx2 avx512f avx512_bf16\n"
    cpuinfo.write_text(f"processor\t: 0\n{first}\nprocessor\t: 1\nmodel name\t: other\n")
    assert cpu_info(cpuinfo) == {
        "model": "AMD EPYC",
        "vector_extensions": ["fma", "avx", "avx2", "avx512f", "avx512_bf16"],
    }
    assert cpu_info(tmp_path / "absent")["vector_extensions"] == []
