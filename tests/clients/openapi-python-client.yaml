# openapi-python-client's configuration (scripts/openapi-clients): no formatter hooks (ruff is
# not part of the test tools); the package is `recal_client`.
project_name_override: recal-client
package_name_override: recal_client
post_hooks: []
