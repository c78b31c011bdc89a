# sphere-triax on Debian trixie's own DOLFINx 0.9 (python3-dolfinx-real, OpenMPI).
#
#   docker build -f containers/Dockerfile -t sphere-triax .
#   docker run --rm sphere-triax make test
#   docker run --rm -v $PWD/results:/src/results sphere-triax \
#       mpirun --allow-run-as-root -n 2 .venv/bin/sphere-triax run demos/scenes/default.toml --out results/default
#
# No Docker engine was available to build this; the same packages and steps were run in a
# debootstrap'ed trixie root file system (see README, "Container").
FROM debian:trixie-slim
ENV DEBIAN_FRONTEND=noninteractive \
    OMPI_MCA_btl=self,sm \
    OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1 \
    MPLBACKEND=Agg \
    SPHERE_TRIAX_SYSTEM_DOLFINX=1
RUN apt-get update && apt-get install -y --no-install-recommends \
        python3-dolfinx-real python3-gmsh python3-h5py python3-scipy python3-matplotlib \
        python3-pytest python3-pip python3-venv git make cmake ca-certificates \
    && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY . /src
RUN make setup
CMD ["make", "test"]
