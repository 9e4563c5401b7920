# EZ3D in containers (see docs/operations.md). Build and start on a machine with Docker:
#   docker compose up --build
services:
  capture:
    build: .
    image: ez3d:latest
    command: ["ez3d", "capture", "--bind", "0.0.0.0"]
    environment:
      EZ3D_SOURCE: performer
  solver:
    image: ez3d:latest
    command: ["ez3d", "solver", "--bind", "0.0.0.0", "--capture-host", "capture"]
    environment:
      EZ3D_TOKEN: ${EZ3D_TOKEN:?set EZ3D_TOKEN}
    ports: ["127.0.0.1:8002:8002"]
    depends_on: [capture]
  web:
    image: ez3d:latest
    command: ["ez3d", "web", "--bind", "0.0.0.0", "--solver-host", "solver"]
    depends_on: [solver]
  proxy:
    image: nginx:1.27-alpine
    ports: ["127.0.0.1:8080:8080"]
    depends_on: [web]
