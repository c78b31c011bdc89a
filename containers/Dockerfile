# sphere-triax on Debian trixie's own DOLFINx 0.9.0 (python3-dolfinx-real), from Debian
# packages alone: nothing is fetched from PyPI, so the build needs only the Debian archive.
#
#   containers/check.sh                      # = make container-check: base image, build, checks
#   docker build --network host -f containers/Dockerfile -t sphere-triax .
#   docker run --rm --user "$(id -u):$(id -g)" -v "$PWD":/data -v sphere-triax-cache:/cache \
#       sphere-triax run /data/scene.toml --out /data/out
#
# No registry is needed either: the base image debian:trixie-slim can be made locally with
# `debootstrap --variant=minbase trixie DIR && tar -C DIR -c . | docker import - debian:trixie-slim`
# (check.sh does it when the image is missing). --network host lets apt reach the archive.
FROM debian:trixie-slim

ENV DEBIAN_FRONTEND=noninteractive \
    LANG=C.UTF-8 \
    MPLBACKEND=Agg \
    OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 \
    OMPI_MCA_btl=self,sm \
    OMPI_MCA_rmaps_base_oversubscribe=1

# python3-tqdm: the progress bars, a dependency of the package (pip below runs with --no-deps).
# libopenblas0-serial: without it (--no-install-recommends) LAPACK/BLAS is Debian's reference
# implementation and MUMPS factorises about 2x slower. python3-venv: a venv over the system's
# site-packages, so that the console script sits beside the interpreter (the tests look there).
RUN apt-get update \
    && apt-get install -y --no-install-recommends \
        python3-dolfinx-real python3-gmsh python3-h5py python3-scipy python3-matplotlib \
        python3-tqdm python3-pytest python3-setuptools python3-venv libopenblas0-serial \
    && rm -rf /var/lib/apt/lists/*

# The form cache (FFCx/DOLFINx JIT modules in $XDG_CACHE_HOME/fenics): mount a volume on
# /cache so that each `docker run` does not compile the forms again (a new volume starts as a
# copy of this folder). World-writable and sticky, so that root and --user runs share it.
ENV XDG_CACHE_HOME=/cache \
    PATH=/opt/venv/bin:$PATH
RUN mkdir -p /cache/fenics && chmod 1777 /cache /cache/fenics \
    && python3 -m venv --system-site-packages /opt/venv

WORKDIR /src
COPY . /src
# The commit the sources are from (the image has no .git): check.sh passes
# --build-arg GIT_SHA="$(git rev-parse HEAD)"; output.git_sha reads it for run.json and the
# batch manifest. Without it they say 'unknown'.
ARG GIT_SHA=unknown
# Offline: Debian's setuptools is the build backend (no build isolation, no index, no deps).
RUN printf '%s\n' "$GIT_SHA" > python/sphere_triax/GIT_SHA \
    && pip install -q --disable-pip-version-check --no-index --no-deps --no-build-isolation -e . \
    && python -c 'import sphere_triax.compat as c, gmsh; print("DOLFINx", c.DOLFINX_VERSION, "gmsh", gmsh.__version__)'

WORKDIR /data
ENTRYPOINT ["sphere-triax"]
CMD ["--help"]
