# HTTPS/WSS through the proxy: docker compose -f docker-compose.yml -f docker-compose.tls.yml up
# Certificate: your venue's, or a test pair: scripts/make-test-cert deploy/nginx/tls localhost
services:
  proxy:
    environment:
      EZ3D_TLS_PORT: "8443"
      EZ3D_TLS_CERT: /etc/nginx/tls/cert.pem
      EZ3D_TLS_KEY: /etc/nginx/tls/key.pem
    volumes:
      - ./deploy/nginx/tls-templates/ez3d-tls.conf.template:/etc/nginx/templates/ez3d-tls.conf.template:ro
      - ${EZ3D_TLS_DIR:-./deploy/nginx/tls}:/etc/nginx/tls:ro
    ports:
      - "127.0.0.1:8443:8443"
