//! Parsers for command-line values shared by several subcommands.

/// `X,Y,Z` → three numbers.
pub fn vec3(s: &str) -> Result<[f64; 3], String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != 3 {
        return Err(format!(
            "expected three comma-separated numbers X,Y,Z, found `{s}`"
        ));
    }
    let mut out = [0.0; 3];
    for (o, p) in out.iter_mut().zip(&parts) {
        *o = p
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("`{p}` is not a finite number"))?;
    }
    Ok(out)
}

/// Noise levels: a class name, `none`, or `ARW,VRW` in °/√h and µg/√Hz.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Noise {
    pub arw_deg_sqrt_h: f64,
    pub vrw_ug_sqrt_hz: f64,
}

pub fn noise(s: &str) -> Result<Noise, String> {
    if s == "none" {
        return Ok(Noise {
            arw_deg_sqrt_h: 0.0,
            vrw_ug_sqrt_hz: 0.0,
        });
    }
    if let Some(c) = crate::nav::sensor_class::SensorClass::named(s) {
        return Ok(Noise {
            arw_deg_sqrt_h: c.arw_deg_sqrt_h,
            vrw_ug_sqrt_hz: c.vrw_ug_sqrt_hz,
        });
    }
    let (a, v) = s.split_once(',').ok_or_else(|| {
        format!("expected navigation, intermediate, none or ARW,VRW, found `{s}`")
    })?;
    let num = |p: &str| {
        p.trim()
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite() && *v >= 0.0)
            .ok_or_else(|| format!("`{p}` is not a non-negative number"))
    };
    Ok(Noise {
        arw_deg_sqrt_h: num(a)?,
        vrw_ug_sqrt_hz: num(v)?,
    })
}

/// Turn-on repeatability: a class name, `none`, or `GYRO,ACCEL` in °/h and µg (1σ).
pub fn repeatability(s: &str) -> Result<(f64, f64), String> {
    if s == "none" {
        return Ok((0.0, 0.0));
    }
    if let Some(c) = crate::nav::sensor_class::SensorClass::named(s) {
        return Ok((c.repeatability_gyro_deg_h, c.repeatability_accel_ug));
    }
    let n = noise(s)?;
    Ok((n.arw_deg_sqrt_h, n.vrw_ug_sqrt_hz))
}

/// `A,B`: two comma-separated finite numbers (a band, or a start and a length).
pub fn pair(s: &str) -> Result<(f64, f64), String> {
    let parts: Vec<f64> = s
        .split(',')
        .map(|p| p.trim().parse::<f64>().ok().filter(|v| v.is_finite()))
        .collect::<Option<Vec<f64>>>()
        .ok_or_else(|| format!("expected two comma-separated numbers A,B, found `{s}`"))?;
    match parts[..] {
        [a, b] => Ok((a, b)),
        _ => Err(format!(
            "expected two comma-separated numbers A,B, found `{s}`"
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vectors_and_noise_levels_parse_or_say_why_not() {
        assert_eq!(vec3("1, -2.5,3e-3").unwrap(), [1.0, -2.5, 3e-3]);
        assert!(vec3("1,2").unwrap_err().contains("three"));
        assert!(vec3("1,x,2").unwrap_err().contains("`x`"));
        assert_eq!(noise("navigation").unwrap().vrw_ug_sqrt_hz, 10.0);
        assert_eq!(noise("0.01,20").unwrap().arw_deg_sqrt_h, 0.01);
        assert!(noise("loud").is_err());
        assert_eq!(repeatability("intermediate").unwrap(), (0.05, 200.0));
    }
}
