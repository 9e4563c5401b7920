# EZ3D in containers. On a machine with Docker:
#   export EZ3D_TOKEN=$(python3 -c 'import secrets; print(secrets.token_urlsafe(24))')
#   docker compose up --build                      # the whole show on the synthetic performer
#   docker compose up --build --scale web=3        # three web processes behind the proxy
#   docker compose --profile vmc up                # also send VMC to EZ3D_VMC_HOST
#   docker compose -f docker-compose.yml -f docker-compose.tls.yml up   # HTTPS/WSS on 8443
# Then: audience http://127.0.0.1:8080/, operator http://127.0.0.1:8080/operator,
# solver API http://127.0.0.1:8002/docs. See docs/operations.md (cameras, TLS, other hosts).
# The desktop renderer runs on the projector host, not here:  ez3d desktop --fullscreen ...

x-ez3d: &ez3d
  image: ez3d:latest
  restart: unless-stopped
  init: true

x-env: &env
  EZ3D_BIND: 0.0.0.0                 # inside the container; published ports below say who can reach it
  EZ3D_CAPTURE_HOST: capture
  EZ3D_SOLVER_HOST: solver
  EZ3D_DATA_DIR: /data
  EZ3D_LOG_LEVEL: INFO

services:
  capture:
    <<: *ez3d
    build: .                         # the one image every service runs
    command: ["ez3d", "capture"]
    environment:
      <<: *env
      EZ3D_SOURCE: performer         # cameras: set "cameras" and uncomment devices
      EZ3D_FPS: "30"
    # devices:
    #   - /dev/video0:/dev/video0
    #   - /dev/video2:/dev/video2
    # and EZ3D_CAMERAS: "[0, 2]"
    healthcheck:
      test: ["CMD", "ez3d", "ping", "capture"]
      interval: 10s
      timeout: 5s
      retries: 3
      start_period: 30s

  solver:
    <<: *ez3d
    command: ["ez3d", "solver"]
    environment:
      <<: *env
      EZ3D_TOKEN: ${EZ3D_TOKEN:?set EZ3D_TOKEN to the operator token}
    volumes:
      - ez3d-data:/data              # calibrations, performer profiles, takes
    ports:
      - "127.0.0.1:8002:8002"        # operator REST; open it to the show network only with care
    depends_on:
      capture:
        condition: service_started
    healthcheck:
      test: ["CMD", "ez3d", "ping", "solver"]
      interval: 10s
      timeout: 5s
      retries: 3
      start_period: 60s

  web:
    <<: *ez3d
    command: ["ez3d", "web"]
    environment:
      <<: *env
      EZ3D_TOKEN: ${EZ3D_TOKEN:?set EZ3D_TOKEN to the operator token}
    depends_on:
      solver:
        condition: service_started
    healthcheck:
      test: ["CMD", "ez3d", "ping", "web"]
      interval: 10s
      timeout: 5s
      retries: 3
      start_period: 30s
    # no ports: the proxy is the way in; scale with --scale web=N

  proxy:
    image: nginx:1.27-alpine
    restart: unless-stopped
    environment:
      EZ3D_WEB_SERVERS: "server web:8080;"
      EZ3D_PROXY_PORT: "8080"
    volumes:
      - ./deploy/nginx/templates:/etc/nginx/templates:ro
      - ./deploy/nginx/ez3d-locations.conf:/etc/nginx/ez3d-locations.conf:ro
    ports:
      - "127.0.0.1:8080:8080"        # the audience: publish on 0.0.0.0 (or the venue LAN) for a show
    depends_on:
      web:
        condition: service_started
    healthcheck:
      test: ["CMD", "wget", "-q", "-O", "/dev/null", "http://127.0.0.1:8080/api/status"]
      interval: 10s
      timeout: 5s
      retries: 3

  vmc:
    <<: *ez3d
    profiles: ["vmc"]
    command: ["ez3d", "vmc", "--host", "${EZ3D_VMC_HOST:-host.docker.internal}", "--port", "39539"]
    environment:
      <<: *env
    extra_hosts:
      - "host.docker.internal:host-gateway"
    depends_on:
      solver:
        condition: service_started

volumes:
  ez3d-data:
